site_name: flatfloor
site_description: Simulation and control of air-bearing floating platforms on flat-floor spacecraft testbeds
docs_dir: docs
site_dir: site
# the pages link to each other by relative paths; the site works from the file system too
use_directory_urls: false
strict: true
# the README and the benchmark results as pages (docs/hooks.py)
hooks:
  - docs/hooks.py
exclude_docs: |
  hooks.py
  sphinx_roles.py

theme:
  name: material
  # no web fonts: the site builds and reads without a network
  font: false
  features:
    - navigation.sections
    - navigation.top
    - content.code.copy
    - search.highlight

plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [src]
          options:
            # the docstrings' :class:`…` references as links (docs/sphinx_roles.py)
            extensions:
              - docs/sphinx_roles.py:SphinxRoles
            docstring_style: numpy
            show_source: false
            show_root_heading: true
            show_root_full_path: true
            show_symbol_type_heading: true
            show_signature_annotations: true
            separate_signature: true
            members_order: source
            filters: ["!^_"]
            merge_init_into_class: true
            heading_level: 2

markdown_extensions:
  - admonition
  - attr_list
  - tables
  - toc:
      permalink: true
  - pymdownx.superfences
  - pymdownx.highlight
  - pymdownx.details
  # --8<-- "FILE": a file of the repository shown in a page (paths from the root)
  - pymdownx.snippets:
      base_path: !relative $config_dir
      check_paths: true

validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn

nav:
  - Home: README.md
  - User's guide: guide.md
  - Tutorials:
      - Your first run: tutorials/first-run.md
      - Your own mission: tutorials/own-mission.md
      - Your own controller: tutorials/own-controller.md
      - A sweep: tutorials/sweep.md
      - Simulation against a recording: tutorials/recording.md
  - Design: design.md
  - Architecture: architecture.md
  - ROS 2: ros2.md
  - Benchmarks: results.md
  - API reference:
      - Python API: api/api.md
      - Configuration: api/config.md
      - Roles: api/roles.md
      - Messages: api/messages.md
      - Output folders: api/folder.md
