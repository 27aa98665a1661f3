site_name: Qolo testbed
site_description: A MuJoCo testbed for Qolo following a target among pedestrians
docs_dir: docs
strict: true
theme:
  name: material
  features:
    - navigation.sections
    - toc.follow
markdown_extensions:
  - toc:
      permalink: true
  - tables
  - admonition
  - pymdownx.highlight
  - pymdownx.superfences
  - md_in_html
validation:
  links:
    not_found: warn
    anchors: warn
    absolute_links: warn
    unrecognized_links: warn
nav:
  - Home: index.md
  - Install: install.md
  - Running: running.md
  - Scenarios: scenarios.md
  - Configuration: configuration.md
  - Metrics: metrics.md
  - Robustness: robustness.md
  - Sweeps and regression: sweeps.md
  - Crowd-navigation baselines: baselines.md
  - Learning environments: environments.md
  - Performance:
      - Figures: performance.md
      - Reading the figures: performance-notes.md
  - The thesis's tests: thesis.md
  - Architecture: architecture.md
  - Development: development.md
