# The documentation site. Build from the repository root (CI does, with --strict):
#   .venv/bin/mkdocs build --strict -f docs/mkdocs.yml -d "$(mktemp -d)"
# Nothing is fetched at build time: no web fonts, no social cards, no privacy downloads.
site_name: suspscan
site_description: Sensor fault diagnosis for suspension accelerometers
docs_dir: site
use_directory_urls: false

theme:
  name: material
  font: false
  features:
    - navigation.sections
    - content.code.copy

hooks:
  - hooks.py

markdown_extensions:
  - attr_list
  - admonition
  - tables
  - toc:
      permalink: true
  - pymdownx.superfences

plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          paths: [..]
          options:
            docstring_style: numpy
            show_source: false
            show_root_heading: true
            members_order: source
            heading_level: 2

validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn

nav:
  - Home: index.md
  - Getting started: getting-started.md
  - Your own log: your-own-log.md
  - Vehicle configs: vehicles.md
  - Log formats: log-formats.md
  - Commands: commands.md
  - Diagnosis:
      - The verdict and the detectors: verdict.md
      - The decision and its budget: decision.md
      - The evaluator: evaluator.md
      - The whole car and parity: whole-car.md
      - The observer: observer.md
      - Sensor layouts: layouts.md
      - The paper's comparison: comparison.md
  - Results:
      - Reports: reports.md
      - Batch: batch.md
      - JSON documents: json.md
  - Benchmarks: benchmarks.md
  - Layout and architecture: layout.md
  - Streaming (design, partly built): streaming.md
  - API reference: api.md
