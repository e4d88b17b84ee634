site_name: winjax
site_description: "A KUKA iiwa learns to pick up and install a window: MuJoCo MJX and pure-JAX PPO with demonstrations"
docs_dir: docs
# The scripts beside the pages (pictures, config reference, the hook) are not part of the site.
exclude_docs: |
  *.py
hooks:
  - docs/hooks.py
theme:
  name: material
  features:
    - navigation.sections
    - content.code.copy
markdown_extensions:
  - admonition
  - attr_list
  - tables
  - toc:
      permalink: true
  - pymdownx.superfences
  - pymdownx.highlight
  - pymdownx.arithmatex:
      generic: true
plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          paths: [.]
          options:
            docstring_style: google
            docstring_options:
              # Many Args entries describe shapes rather than restate the annotation.
              warn_missing_types: false
            show_source: false
            show_root_heading: true
            show_root_full_path: true
            members_order: source
            filters: ["!^_"]
            heading_level: 3
            merge_init_into_class: true
validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn
nav:
  - Home: index.md
  - Guide:
      - The task: task.md
      - The learner: learner.md
      - Demonstrations: demonstrations.md
      - Exporting a policy: export.md
      - Recording and watching in a browser: web.md
      - Several GPUs: gpus.md
      - Notebooks: notebooks.md
  - Benchmarks:
      - The convergence benchmark: convergence.md
      - Throughput: throughput.md
      - Published results: results.md
      - Findings: findings.md
  - Reference:
      - Configuration: config.md
      - API: api.md
      - Changelog: changelog.md
