"""The pedestrian crossing model of Section III-B.

- ``gaps``: the gap of Table I and gap starts (Assumption 3);
- ``features``: the five Table I features;
- ``behaviour``: the ground-truth behaviour that synthesized and simulated pedestrians follow;
- ``synth``: synthesized crossing sessions written to parquet;
- ``gap_model``: the SVM + Platt gap-acceptance classifier (train, save, load, fast evaluation);
- ``predictor``: the hybrid automaton with a Kalman filter, predicting 5 s ahead.
"""

from bmpc.pedestrian.states import State

__all__ = ["State"]
