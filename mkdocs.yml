# The documentation site: `make docs` copies the figures into docs/img/ and builds into out/site.
site_name: ddct-gym
site_description: A Gymnasium environment for gear shifts of a dry dual-clutch transmission
docs_dir: docs
strict: true

theme:
  name: material
  font: false  # system fonts: the built site loads nothing from elsewhere
  features:
    - content.code.copy
    - navigation.sections
    - toc.follow

nav:
  - Overview: index.md
  - Physics: physics.md
  - Environment: environment.md
  - Drive cycles: drive_cycle.md
  - Baselines: baselines.md
  - Agents: agents.md
  - Results: results.md
  - Experiments: experiments.md
  - Ray: ray.md

markdown_extensions:
  - tables
  - admonition
  - toc:
      permalink: true
  - pymdownx.highlight
  - pymdownx.superfences

validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn
