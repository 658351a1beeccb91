site_name: asv-envs
site_description: Multi-vessel CyberShip II formation-control environments for Gymnasium and PettingZoo
docs_dir: docs
exclude_docs: |
  make_figures.py
  hooks.py
  img/**/metrics.json
hooks:
  - docs/hooks.py
theme:
  name: material
  features:
    - navigation.sections
    - navigation.top
    - content.code.copy
  palette:
    - scheme: default
      primary: indigo
      toggle: {icon: material/brightness-7, name: dark mode}
    - scheme: slate
      primary: indigo
      toggle: {icon: material/brightness-4, name: light mode}
nav:
  - Home: index.md
  - Environments:
      - ASVFormation-v0: envs/asv_formation.md
      - ASVFormationResidual-v0: envs/asv_formation_residual.md
      - parallel_env (PettingZoo): envs/parallel_env.md
      - Underactuated variant: underactuated.md
  - Tutorials:
      - Train a residual policy: tutorials/residual.md
      - Write a controller: tutorials/controller.md
      - Run on a Ray cluster: tutorials/ray_cluster.md
  - Reproduction (Peng et al. 2020): reproduction.md
  - Benchmark: benchmark.md
  - API reference: api.md
markdown_extensions:
  - admonition
  - attr_list
  - tables
  - toc: {permalink: true}
  - pymdownx.details
  - pymdownx.highlight
  - pymdownx.superfences
  - pymdownx.arithmatex: {generic: true}
plugins:
  - search
  - markdown-exec
  - mkdocstrings:
      handlers:
        python:
          paths: [.]
          options:
            docstring_style: google
            docstring_options:
              warn_unknown_params: false
              warn_missing_types: false
            show_source: false
            show_root_heading: true
            show_signature_annotations: true
            separate_signature: true
            members_order: source
            merge_init_into_class: true
            heading_level: 2
validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn
