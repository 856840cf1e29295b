site_name: ast_toolkit
site_description: Adaptive stress testing of a COM/MON fly-by-wire pitch law on a JSBSim A320 landing
docs_dir: docs
site_dir: build/site
strict: true
exclude_docs: |
  *.py

theme:
  name: material
  features:
    - navigation.sections
    - navigation.indexes
    - content.code.copy
    - search.highlight

markdown_extensions:
  - admonition
  - attr_list
  - tables
  - toc:
      permalink: true
  - pymdownx.arithmatex:
      generic: true
  - pymdownx.highlight
  - pymdownx.superfences

validation:
  omitted_files: info
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn
  not_found: warn

hooks:
  - docs/hooks.py

plugins:
  - search
  - gen-files:
      scripts:
        - docs/gen_pages.py
  - literate-nav:
      nav_file: SUMMARY.md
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
            show_root_full_path: true
            heading_level: 1
            members_order: source
            filters: ["!^_"]
            show_if_no_docstring: false
            merge_init_into_class: true
            show_signature_annotations: true
            separate_signature: true

nav:
  - Home: index.md
  - The model and lane law: model.md
  - Lane laws, plug-ins and FMUs: lane-laws.md
  - Attackers: attackers.md
  - Campaigns: campaigns.md
  - Scenario keys: scenario-keys.md
  - Run folder: run-folder.md
  - Traces: traces.md
  - Reports: reports.md
  - Requirements: requirements.md
  - Python interfaces: python.md
  - Benchmarks: benchmarks.md
  - API reference: reference/
