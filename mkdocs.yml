# The documentation site: `make docs` builds it into site/ (mkdocs build --strict: a warning fails it).
site_name: bmpc
site_description: Behaviour-aware MPC of automated vehicles at unsignalized crosswalks
docs_dir: docs
site_dir: site
strict: true
theme:
  name: material
  features: [navigation.sections, content.code.copy]
nav:
  - Home: index.md
  - Using it:
      - Commands: commands.md
      - Python API: api.md
      - Configuration: configuration.md
      - File formats: formats.md
      - Recordings and the viewer: recordings.md
  - The paper's system:
      - The world: world.md
      - Pedestrian model: pedestrian.md
      - Controllers: controllers.md
      - Simulation: simulation.md
      - Results of a run: results.md
  - Beyond the paper:
      - Scenarios: scenarios.md
      - The careful profile: careful.md
      - The predictor on real tracks: tracks.md
      - Exchange with CommonRoad: commonroad.md
      - Speed: speed.md
  - Layout: layout.md
  - Changes: changelog.md
markdown_extensions:
  - tables
  - admonition
  - toc:
      permalink: true
  - pymdownx.superfences
  - pymdownx.snippets:
      check_paths: true
plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          paths: [.]  # bmpc.analysis lives in analysis/ (installed under bmpc): named analysis.* here
          options:
            docstring_style: numpy
            show_source: false
            show_root_heading: true
            show_root_full_path: false
            heading_level: 3
validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
