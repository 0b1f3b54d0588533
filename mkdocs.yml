site_name: symmotor
site_description: Symbolic dynamics and stability analysis of a multi-context motor controller (CasADi)
docs_dir: docs
# docs/*.py are build helpers (the hook below), not pages or static files.
exclude_docs: |
  /*.py
hooks:
  - docs/hooks.py

theme:
  name: material
  font: false          # system fonts: the site needs no network
  features:
    - navigation.sections
    - navigation.indexes
    - content.code.copy
  palette:
    - scheme: default
      toggle: {icon: material/weather-night, name: Dark mode}
    - scheme: slate
      toggle: {icon: material/weather-sunny, name: Light mode}

markdown_extensions:
  - admonition
  - toc:
      permalink: true
  - pymdownx.arithmatex:
      generic: true
  - pymdownx.superfences
  - pymdownx.highlight

# MathJax is shipped with the site (docs/hooks.py copies it from the jupyter-server-mathjax
# package), so the equations render without a network.
extra_javascript:
  - javascripts/mathjax.js
  - javascripts/mathjax/MathJax.js?config=TeX-AMS-MML_HTMLorMML-full

plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [.]
          options:
            extensions:
              - !relative $config_dir/docs/griffe_ext.py
            docstring_style: numpy
            docstring_section_style: table
            show_source: false
            show_root_heading: true
            show_root_full_path: true
            heading_level: 2
            members_order: source
            merge_init_into_class: true
            separate_signature: true
            show_signature_annotations: true
            filters: ["!^_"]
  - mkdocs-jupyter:
      # The hook adds notebooks/*.py (jupytext percent) to the files; never execute here:
      # `symmotor reproduce` writes the executed versions (see index.md).
      include: ["notebooks/*.py", "notebooks/*.ipynb"]
      execute: false
      include_source: true
      cache: false

nav:
  - Home: index.md
  - Results:
      - Running the reproduction: results/reproduction.md
      - Multipliers and at-rest spectra: results/multipliers.md
      - Bifurcations: results/bifurcations.md
      - Motor-adaptation paradigms: results/paradigms.md
      - Sweeps: results/sweeps.md
      - Retention across seeds: results/retention.md
      - A repertoire of contexts: results/contexts.md
      - Performance: results/performance.md
  - API:
      - symmotor.model: api/model.md
      - symmotor.networks: api/networks.md
      - symmotor.control: api/control.md
      - symmotor.analysis: api/analysis.md
      - symmotor.recipes: api/recipes.md
  # Filled by docs/hooks.py with every notebooks/*.py, in name order.
  - Notebooks: []
