# The documentation site: `make docs` builds it into site/ with --strict (a broken link or a page outside the nav fails)
site_name: vista-exp            # the site's title
docs_dir: docs                  # the Markdown pages
site_dir: site                  # where the built site goes (git-ignored)
strict: true                    # any warning fails the build
theme:                          # how the site looks
  name: material                # mkdocs-material (pinned in pyproject's docs extra)
nav:                            # the pages, in the order the sidebar lists them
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
validation:                     # what counts as a warning (so, under strict, an error)
  nav:                          # the nav against the pages
    omitted_files: warn         # a page left out of the nav
    not_found: warn             # a nav entry naming no page
  links:                        # links inside the pages
    not_found: warn             # a link to no page
    anchors: warn               # a link to no heading
    unrecognized_links: warn    # a link mkdocs cannot resolve
