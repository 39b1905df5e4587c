site_name: suspension-bench
site_description: A hardware-in-the-loop bench for full-car active suspension over CAN
docs_dir: docs
site_dir: site
strict: true
validation:
  anchors: warn
  unrecognized_links: warn
exclude_docs: |
  *.py

theme:
  name: material
  features:
    - content.code.copy
    - navigation.sections

hooks:
  - docs/protocol_tables.py

markdown_extensions:
  - admonition
  - tables
  - toc:
      permalink: true
  - pymdownx.superfences
  - pymdownx.highlight

plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [.]
          options:
            extensions:
              - docs/griffe_roles.py:SphinxRoles
            docstring_style: numpy
            show_source: false
            show_root_heading: true
            show_root_full_path: false
            members_order: source
            show_signature_annotations: true
            separate_signature: true
            filters: ["!^_"]
            heading_level: 2

nav:
  - Home: index.md
  - Tutorial - test your controller / your ECU: tutorial.md
  - The system:
      - Model: model.md
      - Identification: identification.md
      - Control: control.md
      - The bench: bench.md
      - Real bench: real-bench.md
      - CAN codec: bridge-codec.md
      - Logging: bridge-logging.md
      - Faults: faults.md
      - SocketCAN suite: vcan.md
      - Report: report.md
  - API reference:
      - Controller API: api/controller.md
      - Plant model API: api/sim.md
      - Protocol constants: api/protocol.md
      - Scenario files: api/scenario.md
      - pytest plugin: api/pytest-plugin.md
      - Buses, codec and logs: api/bridge.md
  - Contributors:
      - Developing: DEVELOPING.md
      - Contracts: CONTRACTS.md
  - Notes:
      - notes/index.md
      - notes/2026-12-16-soak-runs.md
      - notes/2026-12-16-loop-latency.md
      - notes/2026-12-17-bus-offline.md
      - notes/2026-12-17-mcap-writer-memory.md
      - notes/2026-12-16-fuzz-campaign.md
      - notes/2026-12-21-scenario-times.md
      - notes/2026-12-25-loop-road-adaptive.md
