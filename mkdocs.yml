# The documentation site: `make docs` builds it into site/ with warnings as errors (`mkdocs build --strict`).
site_name: sb3-imagine
site_description: IMAGINE (language-goal imagination) on Stable-Baselines3, with the Playground environment
docs_dir: docs
strict: true

theme:
  name: material
  features:
    - navigation.sections
    - content.code.copy

nav:
  - Home: index.md
  - Architecture: architecture.md
  - The Playground: environment.md
  - Departures from the paper: departures.md
  - How the defaults were chosen: defaults.md
  - Benchmarks: benchmarks.md
  - API:
      - playground_env: api/env.md
      - sb3_imagine: api/agent.md

markdown_extensions:
  - admonition
  - tables
  - toc:
      permalink: true
  - pymdownx.highlight
  - pymdownx.superfences

plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          paths: [.]
          options:
            docstring_style: sphinx
            show_source: false
            show_root_heading: true
            heading_level: 2
            members_order: source
            filters: ["!^_"]

validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn
