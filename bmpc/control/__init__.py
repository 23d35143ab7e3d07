"""Controllers behind one face: ``plan(ego, obstacles=(), leader=None, pedestrians=()) -> Plan``."""

from bmpc.control.baseline import BaselineFSM
from bmpc.control.bmpc import BMPC
from bmpc.control.types import EgoState, Plan

__all__ = ["BMPC", "BaselineFSM", "EgoState", "Plan"]
