site_name: rgmt
site_description: Robust, general whole-body motion tracking for the Unitree G1, built from TorchRL components
docs_dir: docs
strict: true
validation:
  links:
    anchors: warn  # a link to a missing heading fails --strict

theme:
  name: material
  features:
    - navigation.sections
    - navigation.top
    - navigation.indexes
    - content.code.copy
    - search.highlight

markdown_extensions:
  - admonition
  - attr_list
  - tables
  - toc:
      permalink: true
  - pymdownx.superfences
  - pymdownx.highlight
  - pymdownx.inlinehilite
  - pymdownx.arithmatex:
      generic: true

plugins:
  - search
  - autorefs
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: ["."]
          options:
            docstring_style: google
            docstring_options:
              warn_missing_types: false  # most parameters are typed in the signature; griffe wants every one
            extensions:
              - docs/griffe_rst_roles.py:RstRoles
            show_root_heading: true
            show_root_full_path: true
            show_source: false
            show_signature_annotations: true
            separate_signature: true
            members_order: source
            filters: ["!^_"]
            heading_level: 2
            merge_init_into_class: true
            summary: true

nav:
  - Home: index.md
  - Getting started: getting-started.md
  - Concepts: concepts.md
  - How-to guides:
      - guides/index.md
      - Bring your own motions: guides/motions.md
      - Train a general tracker on a corpus: guides/corpus.md
      - Train on a GPU, GPUs and machines: guides/scaling.md
      - Evaluate and compare: guides/evaluate.md
      - Watch a policy (viewer, browser, video): guides/watch.md
      - The noise sweep: guides/noise-sweep.md
      - Export to ONNX, run without torch: guides/export.md
      - Stream a reference in real time: guides/streaming.md
      - Run on the Unitree G1 (DDS): guides/robot.md
      - Use rgmt in your own loop: guides/own-loop.md
      - Use a released policy in your own code: guides/own-code.md
  - Results:
      - results/index.md
      - CPU training runs: results/cpu-runs.md
      - The cpu preset's settings: results/cpu-preset.md
      - The turn study: results/turn.md
      - The walking segment: results/walking.md
      - Walking across people (LAFAN1): results/walking-corpus.md
      - Released trackers (TWIST2): results/peers.md
      - Robustness, noise sweeps and attention: results/robustness.md
      - DDS parity: results/dds-parity.md
      - The general tracker's run: results/general-tracker.md
      - Tables (b) and (c) at CPU scale: results/ablations.md
      - Benchmarks: results/benchmarks.md
  - API reference:
      - api/index.md
      - rgmt.motion: api/motion.md
      - rgmt.envs: api/envs.md
      - rgmt.transforms: api/transforms.md
      - rgmt.policy: api/policy.md
      - rgmt.modules: api/modules.md
      - rgmt.objectives: api/objectives.md
      - rgmt.training: api/training.md
      - rgmt.evaluation: api/evaluation.md
      - rgmt.deploy: api/deploy.md
      - rgmt.viz: api/viz.md
      - rgmt.errors: api/errors.md
exclude_docs: |
  *.py
