# The docs site: `make docs` (tools/docs_pages.py writes docs/results/ from experiments/results/, then
# mkdocs builds with --strict, so a broken link or reference fails the build).
site_name: jaxnav
site_description: Instruction-following robot navigation in JAX/Flax
docs_dir: docs
site_dir: build/site
theme:
  name: material
  features: [navigation.sections, content.code.copy]
plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          paths: [.]
          options:
            show_source: false
            members_order: source
            docstring_style: google
            show_if_no_docstring: false
markdown_extensions:
  - tables
  # `--8<-- "experiments/results/X.md"` includes a result file at build time: no number copied by hand.
  - pymdownx.snippets:
      base_path: ["."]
      check_paths: true
  - admonition
  - toc:
      permalink: true
nav:
  - Home: index.md
  - Getting started: getting-started.md
  - Guides:
      - Your building as a scene: guides/your-building.md
      - A robot's recordings to a policy: guides/robot-recordings.md
      - Training at scale (fine-tuning, devices, bf16, memory): guides/training-at-scale.md
      - Around a run (trackers, Rerun, the GPU check): guides/around-a-run.md
      - Driving a real robot (the server, the client, the ROS bridge): guides/serving.md
      - When something goes wrong: errors.md
  - The paper's tables: paper-tables.md
  - Results:
      - Measured: measured.md
      - Every result file: results/index.md
  - Design:
      - The design: design.md
      - What is where: layout.md
      - Tests: tests.md
  - API reference: api.md
  - Changelog: changelog.md
not_in_nav: |
  results/*.md
  changelog.md
