site_name: grare-sim
site_description: The GraRe grasp re-ranking experiment as a reproducible MuJoCo bin-picking benchmark
docs_dir: docs
site_dir: site
strict: true
use_directory_urls: false

validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn

theme:
  name: material
  features:
    - navigation.sections
    - navigation.top
    - content.code.copy
    - search.highlight

nav:
  - Home: index.md
  - Getting started: getting-started.md
  - The cell: cell.md
  - Protocols: protocols.md
  - Metrics: metrics.md
  - Detectors: detectors.md
  - Published weights: weights.md
  - GraRe and training: grare.md
  - Extending: extending.md
  - Environment GraRePick-v0: environment.md
  - Reproducibility: reproducibility.md
  - Results: results.md
  - Deviations from the paper: deviations.md
  - Rerun viewing: rerun.md
  - Command line: cli.md
  - API reference:
      - Public API: api/index.md
      - grare_sim.gym_env.pick_env: api/pick_env.md
      - grare_sim.detectors.base: api/detectors.md
      - grare_sim.orders.base: api/orders.md
      - grare_sim.robots: api/robots.md
      - grare_sim.types: api/types.md
      - grare_sim.sim.suites: api/suites.md
      - grare_sim.errors: api/errors.md

hooks:
  - scripts/docs_hooks.py

markdown_extensions:
  - admonition
  - attr_list
  - tables
  - toc:
      permalink: true
  - pymdownx.highlight
  - pymdownx.superfences

plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [.]
          options:
            extensions:
              - scripts/griffe_sphinx_roles.py:SphinxRoles
            docstring_style: google
            docstring_options:
              warn_unknown_params: false
              warn_missing_types: false
            show_source: false
            show_root_heading: true
            show_root_full_path: true
            show_if_no_docstring: true
            show_signature_annotations: true
            separate_signature: true
            members_order: source
            filters: ["!^_"]
            heading_level: 3
