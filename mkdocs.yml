site_name: ivy_async
site_description: >-
  Command-based control flow for robots on anyio: requirements, priorities, queues and true
  suspend/resume, on asyncio and trio.
repo_name: ivy_async
docs_dir: docs
strict: true

# Notes beside the pages (a vendored file's provenance) are not part of the site.
exclude_docs: |
  _*.md

# Every page must be reachable: a page on disk but missing from nav fails the strict build.
validation:
  nav:
    omitted_files: warn
  # A link to a heading (or an {#id}) that does not exist fails the strict build too.
  anchors: warn

theme:
  name: material
  # No web fonts: the site must read the same with no network (in the pits at a competition).
  font: false
  features:
    - navigation.sections
    - navigation.indexes
    - toc.integrate
    - navigation.top
    - navigation.footer
    - content.code.copy
    - content.tabs.link
    - search.suggest
  palette:
    - scheme: default
      primary: green
      accent: light green
      toggle:
        icon: material/weather-night
        name: Dark mode
    - scheme: slate
      primary: green
      accent: light green
      toggle:
        icon: material/weather-sunny
        name: Light mode

# Diagrams render offline: mermaid's browser bundle is vendored (docs/assets/javascripts/_VENDORED.md
# says how to update it). Material uses a global `mermaid` when there is one instead of its CDN copy.
extra_javascript:
  - assets/javascripts/mermaid.min.js

extra_css:
  - stylesheets/extra.css

markdown_extensions:
  - admonition
  - attr_list
  - def_list
  - md_in_html
  - tables
  - toc:
      permalink: true
  - pymdownx.details
  - pymdownx.highlight:
      anchor_linenums: true
  - pymdownx.inlinehilite
  - pymdownx.superfences:
      custom_fences:
        - name: mermaid
          class: mermaid
          format: !!python/name:pymdownx.superfences.fence_code_format
  - pymdownx.tabbed:
      alternate_style: true
  # The changelog page includes CHANGELOG.md from the top of the repository.
  - pymdownx.snippets:
      base_path: ["."]
      check_paths: true

plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [.]
          options:
            docstring_style: sphinx
            show_source: false
            show_root_heading: true
            show_root_full_path: false
            show_symbol_type_heading: true
            members_order: source
            merge_init_into_class: true
            separate_signature: true
            show_signature_annotations: true
            signature_crossrefs: true
            filters: ["!^_"]
            heading_level: 2

nav:
  - Home: index.md
  - Learn:
      - Installation: installation.md
      - What are commands?: commands.md
      - Writing commands three ways: writing-commands.md
      - The checkpoint rule and suspension: checkpoints.md
      - Requirements and priorities: arbitration.md
      - Compositions: compositions.md
      - Utilities and decorators: utilities.md
      - Bindings and default commands: bindings.md
      - "Robot loops: async, sync, RobotPy, OpMode": robot-loops.md
      - Testing your robot code: testing.md
  - Operate:
      - Observability: observability.md
      - Dashboards and logs: dashboards.md
      - "Replay: every match reproducible": replay.md
  - Porting:
      - From Ivy (Java): porting-from-ivy.md
      - From robotpy commands2: porting-from-commands2.md
  - Help:
      - Troubleshooting: troubleshooting.md
      - Glossary: glossary.md
      - Changelog: changelog.md
  - Design:
      - Architecture and invariants: design.md
      - Decisions the rules leave open: decisions.md
      - Benchmarks: benchmarks.md
      - "Reliability: nothing is ever lost": reliability.md
  - API reference:
      - api/index.md
      - Commands and runs: api/commands.md
      - Compositions and utilities: api/compositions.md
      - The scheduler and clocks: api/scheduler.md
      - Synchronous loops: api/sync.md
      - RobotPy and subsystems: api/robotpy.md
      - Bindings and gamepads: api/bindings.md
      - Events, traces, live view: api/observability.md
      - Dashboards and data logs: api/nt.md
      - Replay: api/replay.md
      - Testing helpers: api/testing.md
      - Errors: api/errors.md
  - Contributing:
      - Writing these docs: contributing-docs.md
