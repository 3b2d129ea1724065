site_name: jaxmbd
site_description: Differentiable planar multibody dynamics in JAX for biomechanics
docs_dir: docs
strict: true
theme:
  name: material
  features:
    - content.code.copy
markdown_extensions:
  - tables
  - admonition
  - toc:
      permalink: true
  - pymdownx.highlight
  - pymdownx.superfences
  - pymdownx.arithmatex:
      generic: true
plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          # fitting/ and datasets/ are installed as jaxmbd.fitting and jaxmbd.datasets (pyproject
          # package-dir), which griffe cannot follow: their pages load them from the source tree
          paths: [.]
          options:
            docstring_style: google
            show_source: false
            show_root_heading: true
            show_root_full_path: false
            show_signature_annotations: false
            separate_signature: true
            members_order: source
            filters: ["!^_"]
            show_if_no_docstring: false
            heading_level: 2
nav:
  - Home: index.md
  - Getting started: getting-started.md
  - Conventions: conventions.md
  - Architecture: architecture.md
  - Model file format: model-format.md
  - Analyses:
      - Kinematics: analyses/kinematics.md
      - Forward dynamics: analyses/forward-dynamics.md
      - Inverse dynamics: analyses/inverse-dynamics.md
  - Gait data: datasets.md
  - Fitting: fitting.md
  - Design sweeps: sweeps.md
  - Contact: contact.md
  - Contact fitted to GRF: contact-fitting.md
  - Examples: examples/index.md
  - API reference:
      - Models and analyses: api/engine.md
      - Constraints and forces: api/elements.md
      - Biomechanics: api/biomech.md
      - Plotting: api/plotting.md
      - Fitting: api/fitting.md
      - Sweeps: api/sweep.md
      - Datasets: api/datasets.md
