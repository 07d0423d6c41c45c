# The documentation site: `make docs` builds it into site/ with --strict (a broken link or a page outside the nav fails)
site_name: vista-exp
docs_dir: docs
site_dir: site
strict: true
theme:
  name: material
nav:
  - Home: index.md
  - Running the benchmarks: running.md
  - Simulators and evaluation: simulators.md
  - Training: training.md
  - The pipeline: pipeline.md
  - Past one machine: scale-out.md
  - Tracks: tracks.md
  - The OFT head: oft.md
  - Visual conditioning: visual-conditioning.md
  - Fidelity to the paper: fidelity.md
  - The episode store: data.md
  - Policies: policies.md
  - Backbones: backbones.md
  - Bad input: bad-input.md
  - Benchmarks: benchmarks.md
  - Tests: tests.md
  - Extending: extending.md
validation:
  nav:
    omitted_files: warn
    not_found: warn
  links:
    not_found: warn
    anchors: warn
    unrecognized_links: warn
