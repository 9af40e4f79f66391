# The documentation site: `pip install -e '.[docs]'`, then `mkdocs serve` (or `mkdocs build --strict`,
# which tests/test_docs.py runs). Pages live in docs/; a new page gets a line in `nav` below.
site_name: spatialpend
site_description: Reproduce, check and go beyond "Design and control of spatial inverted pendulum with two degrees of freedom"
docs_dir: docs
strict: true

theme:
  name: material
  features:
    - navigation.sections
    - navigation.top
    - content.code.copy
    - search.highlight

nav:
  - Home: index.md
  - Getting started: getting-started.md
  - Reproducing the paper:
      - Our reading and the report: reproducing.md
      - "Section 2: mechanism and GA": mechanism.md
      - "Sections 2.3, 3.2: dynamics and linearisation": model.md
      - "Sections 3.1, 3.2, 4: controllers and simulation": controllers.md
      - "Section 4: sweeps": sweeps.md
      - Findings: FINDINGS.md
  - Beyond the paper:
      - On a rig: rig.md
      - The rig model: RIG.md
      - Robustness benchmark: benchmark.md
      - "Tuning gains against the scorecard": tune.md
      - MuJoCo cross-check: validate.md
      - Compiled engine: engine.md
      - Regions of attraction: roa.md
      - "Export: C for the rig's microcontroller": export.md
  - Open platform:
      - Your own controller or policy: own-controller.md
      - "Gymnasium environment: train a policy": gymnasium.md
      - "Your rig's logs: system identification": identify.md
  - Reference:
      - Configuration: configuration.md
      - Input, cost and run folders: input-and-run-folders.md
      - Command line: cli.md
      - Python API: api.md
  - Extending: extending.md
  - Contributing: contributing.md

validation:
  nav:
    omitted_files: warn      # with strict: a page missing from nav fails the build
    not_found: warn
  links:
    not_found: warn
    anchors: warn
    unrecognized_links: warn

markdown_extensions:
  - admonition
  - attr_list
  - tables
  - toc:
      permalink: true
  - pymdownx.superfences
  - pymdownx.highlight
  - pymdownx.snippets:
      base_path: [.]          # the repository root (tests/test_docs.py builds from there)
      check_paths: true       # a missing included file fails the build
  - mkdocs-click

plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          options:
            docstring_style: numpy
            show_source: false
            show_root_heading: true
            members_order: source
            heading_level: 2
