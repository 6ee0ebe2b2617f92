site_name: OVE6D-Sim
site_description: Depth-based 6D pose estimation of unseen objects (OVE6D) in a MuJoCo tabletop world.
docs_dir: docs
site_dir: site
strict: true
exclude_docs: |
  _griffe/
  tables/
validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn
theme:
  name: material
  features:
    - navigation.sections
    - navigation.top
    - content.code.copy
    - search.highlight
markdown_extensions:
  - admonition
  - tables
  - toc:
      permalink: true
  - pymdownx.superfences
  - pymdownx.snippets:
      base_path: ["."]
      check_paths: true
plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          paths: ["."]
          options:
            extensions:
              - docs/_griffe/sphinx_roles.py:SphinxRoles
            docstring_style: google
            show_source: false
            show_root_heading: true
            heading_level: 2
            members_order: source
            filters: ["!^_"]
            merge_init_into_class: true
            show_signature_annotations: true
            separate_signature: true
nav:
  - Home: index.md
  - Getting started: getting-started.md
  - Uses:
      - Estimate poses of your own meshes: estimating-poses.md
      - Stress-test under occlusion: benchmarks.md
      - Masks from depth: segmentation.md
      - Train and evaluate a pick policy: perception-in-the-loop.md
      - Training data and the network: network.md
      - Read and write BOP datasets: bop.md
  - Environments:
      - Scenes, resets and the soak: environments/index.md
      - ClutterPick-v0: environments/clutter-pick.md
      - ClutterGrasp-v0: environments/clutter-grasp.md
      - ClutterPickGoal-v0: environments/clutter-pick-goal.md
  - The estimator:
      - Which stage fails: stage_failures.md
      - N, K, P ablation: ablation.md
  - Objects: objects.md
  - Reliability: reliability.md
  - Scaling out: scaling-out.md
  - File formats: formats.md
  - Commands: commands.md
  - Architecture: architecture.md
  - Measured: measured.md
  - API reference:
      - Estimator: api/estimator.md
      - Codebooks: api/codebooks.md
      - Network and weights: api/network.md
      - Segmentation and identification: api/segmentation.md
      - Metrics: api/metrics.md
      - Environments and wrappers: api/envs.md
  - Changelog: changelog.md
