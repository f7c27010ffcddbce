# The user documentation: `make docs` builds it strictly (every warning is an error) into build/site.
# Offline by construction: no web fonts (theme.font: false), no plugin that fetches anything; the
# reference pages are generated from the code at build time by the hooks in docs/hooks/.
site_name: platoon_env
site_description: Leader-follower platooning of differential-drive robots with laser-based SLAM, as a multi-agent RL environment
site_dir: build/site
docs_dir: docs
strict: true
use_directory_urls: false  # the built site also works opened from disk (file://)

theme:
  name: material
  font: false
  features:
    - navigation.sections
    - content.code.copy

exclude_docs: |
  hooks/

hooks:
  - docs/hooks/tables.py
  - docs/hooks/cli.py
  - docs/hooks/api.py

plugins:
  - search
  - autorefs
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [.]
          options:
            docstring_style: google
            docstring_options:
              warn_missing_types: false  # the kernels' arguments are typed by their callers, not annotated
            show_source: false
            show_root_heading: true
            show_root_full_path: true
            show_object_full_path: false
            show_symbol_type_heading: true
            members_order: source
            filters: ["!^_"]
            show_submodules: false
            heading_level: 2
            extensions:
              - docs/hooks/rst_roles.py

markdown_extensions:
  - admonition
  - attr_list
  - md_in_html
  - tables
  - toc:
      permalink: true
  - pymdownx.superfences
  - pymdownx.highlight
  - pymdownx.snippets:
      base_path: ["."]
      check_paths: true

validation:
  nav:
    omitted_files: warn
    not_found: warn
  links:
    not_found: warn
    anchors: warn
    unrecognized_links: warn

nav:
  - Getting started: index.md
  - Concepts: concepts.md
  - Environment: environment.md
  - Tasks, scenarios and robots: tasks.md
  - Faults and safety: faults.md
  - Benchmark: benchmark.md
  - SLAM on real logs: slam-logs.md
  - Performance: performance.md
  - CLI reference: cli.md
  - API reference:
      - Overview: api/index.md
  - Changelog: changelog.md
  - History: history.md
