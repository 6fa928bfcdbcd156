site_name: sphjax
site_description: Differentiable weakly compressible SPH in JAX for low-Reynolds blood flow with platelets
docs_dir: docs
exclude_docs: |
  hooks.py
theme:
  name: material
  features:
    - navigation.sections
    - content.code.copy
hooks:
  - docs/hooks.py
markdown_extensions:
  - tables
  - admonition
  - pymdownx.superfences
plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          paths: [.]
          options:
            docstring_style: google
            show_source: false
            members_order: source
            show_root_heading: true
            heading_level: 2
nav:
  - Home: index.md
  - Model: model.md
  - Safety: safety.md
  - Numerics: numerics.md
  - Validation: validation.md
  - Performance: performance.md
  - Stability: stability.md
  - Growth against flow: begent_born.md
  - Pulsatile flow: pulsatile.md
  - Stenosis: stenosis.md
  - Sweeps and ensembles: sweeps.md
  - Fitting: fitting.md
  - Reproducing the paper: reproducing.md
  - Decisions: decisions.md
  - Figures: figures.md
  - API reference: api.md
