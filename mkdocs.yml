# The documentation site: `make docs` builds it into site/ (mkdocs build --strict, offline).
site_name: eetrack
site_description: Markerless 3D human motion capture from calibrated multi-view video
docs_dir: docs
site_dir: site
strict: true
use_directory_urls: false   # site/index.html and its links work opened from disk
theme:
  name: material
  font: false            # no web fonts: the site works offline
  features:
    - navigation.sections
    - content.code.copy
nav:
  - Home: index.md
  - Commands: commands.md
  - Calibration: calibration.md
  - Methods: methods.md
  - File formats: formats.md
  - Synchronisation: sync.md
  - Results:
      - Results: results.md
      - Against Pose2Sim: compare_pose2sim.md
  - Several people: multi-person.md
  - Performance: performance.md
  - Datasets:
      - HumanEva-I: datasets.md
      - HumanEva-I file format: humaneva-format.md
  - Known limitations: limitations.md
  - Development:
      - Development: development.md
      - Data flow: data-flow.md
      - Conventions: conventions.md
  - API reference: api.md
plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          paths: [src]
          options:
            docstring_style: numpy
            show_source: false
            show_root_heading: true
            members_order: source
markdown_extensions:
  - admonition
  - tables
  - toc:
      permalink: true
  - pymdownx.superfences
  - pymdownx.highlight
  - pymdownx.arithmatex:
      generic: true
validation:
  links:
    not_found: warn
    anchors: warn
    unrecognized_links: warn
