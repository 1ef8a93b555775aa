# The documentation site: `make docs` (docs/build_site.py stages the pages under build/docs, runs the tutorials
# as notebooks, writes build/mkdocs.yml, which inherits this file and lists every tutorial, then runs
# `mkdocs build --strict`: a broken link or a docstring the API reference cannot read fails the build).
site_name: ARL Toolkit
site_description: Robotic-arm trajectory planning with PPO, SMDP options and MPC, staged from 2D to 3D
docs_dir: build/docs
site_dir: build/site
use_directory_urls: false
strict: true

theme:
  name: material
  features:
    - navigation.sections
    - navigation.top
    - content.code.copy
  palette:
    - scheme: default
      primary: indigo

validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn

markdown_extensions:
  - tables
  - admonition
  - toc:
      permalink: true
  - pymdownx.highlight
  - pymdownx.superfences

plugins:
  - search
  - mkdocs-jupyter:
      execute: false
      include_source: true
      ignore_h1_titles: false
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [api_src]   # relative to build/mkdocs.yml: the package tree docs/build_site.py stages
          options:
            docstring_style: sphinx
            show_source: false
            show_root_heading: true
            show_submodules: false
            members_order: source
            filters: ["!^_"]
            heading_level: 2

nav:
  - Home: index.md
  - Tutorials:   # docs/build_site.py adds one page per tutorial (tutorials/NN_*.py) after the overview
      - Overview: tutorials/index.md
  - Paper to code: paper-to-code.md
  - Glossary: glossary.md
  - Common pitfalls: pitfalls.md
  - Problems: problems.md
  - Results:
      - Reading a comparison: compare.md
      - Measured results: results/index.md
  - API reference:
      - Task (env, observation, reward): api/task.md
      - Control (options, MPC, hybrid): api/control.md
      - Learning (PPO, SMDP, networks): api/rl.md
      - Runs (config, training, evaluation): api/runs.md
      - Worlds (2D and 3D): api/worlds.md
