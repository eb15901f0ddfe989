site_name: jaxengine
site_description: A differentiable, batched engine simulator in JAX, with virtual sensors of combustion from crank speed.
docs_dir: docs
strict: true

theme:
  name: material
  features:
    - navigation.sections
    - navigation.indexes
    - navigation.top
    - navigation.tabs
    - toc.integrate
    - content.code.copy
    - search.highlight
  palette:
    - scheme: default
      primary: blue grey
      accent: deep orange

extra_css:
  - stylesheets/extra.css

hooks:
  - docs/_hooks/docstrings.py

exclude_docs: |
  gen_benchmarks.py
  _hooks/
  benchmarks/_intro/

markdown_extensions:
  - admonition
  - attr_list
  - footnotes
  - tables
  - toc:
      permalink: true
  - pymdownx.details
  - pymdownx.superfences
  - pymdownx.highlight
  - pymdownx.inlinehilite

plugins:
  - search
  - autorefs
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [.]
          options:
            docstring_style: null
            show_source: false
            show_root_heading: true
            show_root_full_path: true
            show_object_full_path: false
            show_symbol_type_heading: true
            show_symbol_type_toc: true
            show_signature_annotations: false
            separate_signature: true
            line_length: 88
            members_order: source
            filters: public
            show_if_no_docstring: false
            inherited_members: false
            heading_level: 2
            show_bases: false
            show_submodules: false

nav:
  - Home: index.md
  - User guide:
      - guide/index.md
      - Simulate an engine and a map: guide/simulate.md
      - Datasets and file formats: guide/datasets.md
      - Beyond one machine (Ray, Zarr, jax.distributed): guide/cluster.md
      - "Cost growth: cycles, cylinders, resolution, parameters": guide/cost.md
      - Sensor models: guide/sensors.md
      - Analyse a pressure trace: guide/analysis.md
      - Real recordings: guide/real_recordings.md
      - Calibrate by gradient descent: guide/calibrate.md
      - A twin of a real engine: guide/twin.md
      - "Virtual sensor: sliding-mode observer": guide/observer.md
      - "Virtual sensor: TDNN": guide/tdnn.md
      - "Virtual sensor: LOLIMOT MFB50": guide/mfb50.md
      - Misfire detection: guide/misfire.md
      - Closed-loop spark control: guide/control.md
      - The training loop: guide/training.md
      - The command line: guide/cli.md
  - Formulation and conventions: formulation.md
  - API reference:
      - api/index.md
      - jaxengine: api/jaxengine.md
      - jaxengine.physics: api/physics.md
      - jaxengine.reduced: api/reduced.md
      - jaxengine.sensors: api/sensors.md
      - jaxengine.analysis: api/analysis.md
      - jaxengine.maps: api/maps.md
      - jaxengine.control: api/control.md
      - jaxengine.io: api/io.md
      - jaxengine.cluster: api/cluster.md
      - jaxengine.recording: api/recording.md
      - jaxengine.presets: api/presets.md
      - jaxengine.cli: api/cli.md
      - estimators:
          - api/estimators/index.md
          - estimators.observer: api/estimators/observer.md
          - estimators.tdnn: api/estimators/tdnn.md
          - estimators.mfb50: api/estimators/mfb50.md
          - estimators.misfire: api/estimators/misfire.md
          - estimators.metrics: api/estimators/metrics.md
          - estimators.baselines: api/estimators/baselines.md
      - fit:
          - api/fit/index.md
          - fit.crank: api/fit/crank.md
          - fit.wiebe: api/fit/wiebe.md
          - fit.tdnn: api/fit/tdnn.md
          - fit.neurofuzzy: api/fit/neurofuzzy.md
          - fit.training: api/fit/training.md
          - fit.twin: api/fit/twin.md
          - fit.control: api/fit/control.md
  - Benchmarks:
      - benchmarks/index.md
      - Simulator: benchmarks/simulator.md
      - Indicating analysis: benchmarks/analysis.md
      - Real recordings: benchmarks/real_data.md
      - Sliding-mode observer: benchmarks/observer.md
      - TDNN: benchmarks/tdnn.md
      - LOLIMOT MFB50: benchmarks/lolimot.md
      - Calibration: benchmarks/fit.md
      - Closed-loop spark control: benchmarks/control.md
  - References: references.md
  - Libraries and why: libraries.md
  - Changelog: changelog.md
