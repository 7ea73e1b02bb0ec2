site_name: Parallax for Blender
site_description: Parallax mapping node groups for Blender (Cycles and EEVEE), verified against true displacement
docs_dir: docs
site_dir: out/site
theme:
  name: mkdocs
  navigation_depth: 3
exclude_docs: |
  hooks/
hooks:
  - docs/hooks/cli_reference.py
  - docs/hooks/tests_reference.py
# --strict turns every warning into a failure: a broken link, a missing anchor, a page left out of nav.
validation:
  nav:
    omitted_files: warn
    not_found: warn
    absolute_links: warn
  links:
    not_found: warn
    anchors: warn
    absolute_links: warn
    unrecognized_links: warn
markdown_extensions:
  - toc:
      permalink: true
  - tables
  - fenced_code
  - admonition
plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [.]
          options:
            show_source: false
            show_root_heading: true
            members_order: source
            docstring_style: null
            show_if_no_docstring: true
            heading_level: 2
nav:
  - Home: index.md
  - User guide:
      - Install and set up: guide/install.md
      - Apply parallax: guide/apply.md
      - Tune layers and depth: guide/layers-depth.md
      - Real materials: guide/real-materials.md
      - True displacement: guide/true-displacement.md
      - Shadows, normals, curved surfaces: guide/shadows-normals-curved.md
      - EEVEE and loops: guide/eevee-loops.md
      - Skipping work (rays, distance, bands, optimize): guide/skipping-work.md
      - The cone method: guide/cone.md
      - An exact method, max-mip: guide/max-mip.md
      - Batch over production files: guide/batch.md
      - Hostile files and faults: guide/hostile-files.md
      - Beyond one machine: guide/farm.md
      - The material library export: guide/library.md
      - Game engines: guide/engines.md
  - Reference:
      - Command line: reference/cli.md
      - Scripting API: reference/api.md
  - Results:
      - Benchmarks: results/benchmark.md
      - Numerical stress: results/stress.md
  - Design notes:
      - Code layout: design/layout.md
      - How the groups are built: design/groups.md
      - What the tests check: design/tests.md
