# The documentation site: pip install -e '.[docs]' && mkdocs serve (or: mkdocs build --strict).
site_name: jvo
site_description: Risk-bounded velocity-obstacle planning for stochastic multi-agent systems
docs_dir: docs
site_dir: site

theme:
  name: material
  features:
    - navigation.sections
    - navigation.top
    - navigation.footer
    - search.highlight
    - content.code.copy
    - toc.follow
  palette:
    - scheme: default
      primary: indigo
      toggle:
        icon: material/brightness-7
        name: Dark mode
    - scheme: slate
      primary: indigo
      toggle:
        icon: material/brightness-4
        name: Light mode

# Broken links and missing anchors are warnings, so `mkdocs build --strict` fails on them.
validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn

markdown_extensions:
  - admonition
  - attr_list
  - md_in_html
  - tables
  - toc:
      permalink: true
  - pymdownx.highlight
  - pymdownx.inlinehilite
  - pymdownx.superfences
  - pymdownx.details

plugins:
  - search
  - mkdocs-jupyter:
      # notebooks/ is reached through the docs/notebooks link. Executed at every build, from
      # their own folder; an error in a cell fails the build. JVO_DOCS_EXECUTE=false skips it.
      include: ["*.ipynb"]
      execute: !ENV [JVO_DOCS_EXECUTE, true]
      allow_errors: false
      cache: false
      include_source: true
      ignore_h1_titles: true  # the nav's short titles
  - mkdocstrings:
      handlers:
        python:
          paths: [.]
          options:
            docstring_style: google
            docstring_options:
              # Shapes and units live in the descriptions; most parameters carry no annotation.
              warn_missing_types: false
            show_source: false
            members_order: source
            filters: ["!^_"]
            heading_level: 2
            show_root_heading: true
            show_root_full_path: true
            show_symbol_type_heading: true
            show_symbol_type_toc: true
            show_signature_annotations: true
            separate_signature: true
            merge_init_into_class: true
            docstring_section_style: list

nav:
  - Home: index.md
  - Getting started: getting-started.md
  - The method: method.md
  - Formulation choices: formulations.md
  - Scenarios and obstacles: scenarios.md
  - The hard path: hard-path.md
  - Baselines: baselines.md
  - Monte-Carlo studies: studies.md
  - Performance: performance.md
  - Notebooks:
      - Antipodal circles: notebooks/01_circle.ipynb
      - The narrow corridor: notebooks/02_corridor.ipynb
      - Baselines: notebooks/03_baselines.ipynb
      - Noise study: notebooks/04_noise_study.ipynb
  - API reference:
      - jvo: api/index.md
      - Parameters: api/params.md
      - Planner: api/planner.md
      - Planner protocols: api/protocols.md
      - Scenarios: api/scenarios.md
      - Simulation: api/simulate.md
      - Rollouts: api/rollouts.md
      - Metrics: api/metrics.md
      - Studies: api/study.md
      - Baselines: api/baselines.md
      - Plots: api/plot.md
      - Animations: api/animate.md
      - Formulation: api/formulation.md
      - Planning internals: api/planning.md
      - bnb: api/bnb.md
