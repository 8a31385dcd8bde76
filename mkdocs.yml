# The documentation site: `make docs` builds it into site/ (strict: any warning fails).
site_name: vpi_marl
site_description: >-
  Vehicle-pedestrian interaction at uncontrolled crossings: the IV 2020 multi-state social
  force framework as a PettingZoo environment with pluggable layers.
strict: true
exclude_docs: |
  hooks.py
hooks:
  - docs/hooks.py

theme:
  name: material
  font: false  # no web fonts: the build and the site work offline
  features:
    - navigation.sections
    - navigation.top
    - content.code.copy

extra_css:
  - stylesheets/extra.css

plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          paths: [.]
          options:
            extensions:
              - docs/hooks.py:RestructuredText
            docstring_style: google
            members_order: source
            filters: ["!^_"]
            show_source: false
            show_root_heading: true
            show_root_full_path: true
            show_signature_annotations: true
            separate_signature: true
            merge_init_into_class: true
            show_if_no_docstring: false
            heading_level: 2

markdown_extensions:
  - admonition
  - attr_list
  - tables
  - toc:
      permalink: true
  - pymdownx.highlight
  - pymdownx.superfences
  - pymdownx.snippets:  # --8<-- "path": include a repository file (the plugin example)
      check_paths: true

nav:
  - Home: index.md
  - Getting started: getting-started.md
  - Concepts: concepts.md
  - The environment: environment.md
  - The batched engine: batched.md
  - Training with TorchRL: training.md
  - Gymnasium and RLlib: gymnasium.md
  - Visualisation: visualisation.md
  - Parameters: parameters.md
  - The models: models.md
  - Euro NCAP tests: ncap.md
  - Crowds: crowds.md
  - Paper vs reference code: paper-vs-reference.md
  - The baseline experiment: experiments.md
  - Real pedestrians: validation.md
  - Calibration: calibration.md
  - Performance: performance.md
  - Plugin author's guide: plugins.md
  - A learned predictor plugin: learned-predictor.md
  - Contributing: contributing.md
  - API reference:
      - Overview: api/index.md
      - vpi_marl: api/package.md
      - crossing_v0: api/crossing_v0.md
      - Gymnasium envs: api/gymnasium.md
      - TorchRL env: api/torchrl.md
      - Parameters: api/params.md
      - Layer contracts: api/protocols.md
      - Kinds, plugins and registry: api/plugins.md
      - Simulation and runner: api/simulation.md
      - Batched engine: api/batched.md
      - Built-in layers: api/layers.md
      - Rewards: api/rewards.md
      - Trained policies: api/policies.md
      - Rendering and video: api/visualisation.md
      - Testing helpers: api/testing.md
      - Experiments: api/experiments.md
      - The VCI datasets: api/vci.md
      - Validation: api/validation.md
      - Calibration: api/calibration.md
      - Euro NCAP tests: api/ncap.md
      - Crowds: api/crowd.md

validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn
