# The documentation site: `make docs` builds it into site/ (git-ignored) with warnings as
# errors; tests/test_docs_site.py opens it in headless Chromium.
site_name: psta
site_description: Proxy-based super-twisting control for quadrotors and aerial manipulators
docs_dir: docs
site_dir: site
strict: true
use_directory_urls: false

theme:
  name: material
  font: false          # no web fonts: the site is read offline, nothing is fetched
  features:
    - navigation.sections
    - search.highlight
    - content.code.copy

plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          paths: [src]
          options:
            docstring_style: numpy
            show_source: false
            show_root_heading: false
            heading_level: 2
            members_order: source

markdown_extensions:
  - tables
  - toc:
      permalink: true
  - admonition
  - pymdownx.highlight
  - pymdownx.superfences

validation:
  nav:
    omitted_files: warn
    not_found: warn
  links:
    not_found: warn
    anchors: warn
    absolute_links: warn
    unrecognized_links: warn

nav:
  - Home: index.md
  - Getting started: getting-started.md
  - Guides:
      - Scenarios: scenarios.md
      - Controllers and the design rule: controllers.md
      - Fly your own vehicle: your-vehicle.md
      - Scaling out: scaling-out.md
  - Results:
      - results/index.md
      - The paper's experiments: results/paper.md
      - Baselines: results/baselines.md
      - At the limits: results/limits.md
      - Faults: results/faults.md
      - Disturbance rejection: results/disturbance.md
      - Latency compensation: results/latency-compensation.md
      - "Latency and noise: the trade-offs": results/latency-tradeoff.md
      - PSTA against PSMC: results/sta-study.md
      - Speed: results/speed.md
      - A controller in your loop: results/embed.md
      - The MuJoCo loop: results/mujoco-loop.md
      - Float32: results/float32.md
      - The laws: results/laws.md
  - Firmware:
      - Fly it on a Crazyflie: firmware/crazyflie.md
      - "Crazyflie: results": firmware/results.md
      - Timing on the Cortex-M4F: firmware/timing.md
  - Architecture: architecture.md
  - API reference:
      - reference/index.md
      - psta.api: reference/api.md
      - psta.core: reference/core.md
      - psta.laws: reference/laws.md
      - psta.controllers.design: reference/design.md
      - psta.geometry: reference/geometry.md
      - psta.integrations: reference/integrations.md
      - psta.firmware, psta.crazyflie: reference/firmware.md
