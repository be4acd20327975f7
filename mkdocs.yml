site_name: dbn3d
site_description: 3D object recognition from RGB-D point clouds, PCL-grade features and a trainable DBN
repo_url: https://example.invalid/dbn3d
docs_dir: docs
site_dir: site
strict: true
nav:
  - Home: index.md
  - Getting started: getting-started.md
  - Concepts: concepts.md
  - Command line: cli.md
  - Python API: api.md
  - Washington dataset and protocols: washington.md
  - Scenes: scenes.md
  - Accuracy on real views: accuracy.md
  - The shipped model: shipped-model.md
  - Generated data: generated-data.md
  - What the demo measures: demo.md
  - Correctness against PCL: correctness.md
  - Benchmarks: benchmarks.md
  - Reliability: reliability.md
  - Design: design.md
  - Tutorial: tutorial.md
  - Reference:
      - reference/cloud-io.md
      - reference/filters-normals-search.md
      - reference/keypoints-features.md
      - reference/learn.md
      - reference/pipeline.md
      - reference/store-protocols-evaluate.md
      - reference/scenes.md
      - reference/datasets.md
      - reference/errors.md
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
            show_signature_annotations: true
            separate_signature: true
            members_order: source
            filters: ["!^_"]
            show_submodules: false
markdown_extensions:
  - tables
  - toc:
      permalink: true
  - admonition
