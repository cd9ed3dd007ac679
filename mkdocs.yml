# The documentation site: mkdocs build --strict (CI), mkdocs serve (locally).
# Pages that are not in the nav are still built; add new pages to the section they belong to.
site_name: robustrl
site_description: Adversarial robustness audits for reinforcement-learning agents in two-player games.
docs_dir: docs
site_dir: site
# The site must work opened from disk (file://) and offline: page URLs end in .html, and
# nothing is fetched from the network (no web fonts, no CDN scripts).
use_directory_urls: false
strict: true
exclude_docs: |
  *.py
  __pycache__/

theme:
  name: material
  font: false
  features:
    - navigation.sections
    - navigation.top
    - content.code.copy
    - search.suggest
  palette:
    scheme: default

extra_css:
  - stylesheets/extra.css

hooks:
  - docs/hooks.py

plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [.]
          options:
            docstring_style: google
            show_source: false
            show_root_heading: true
            show_root_full_path: true
            members_order: source
            filters: ["!^_"]
            show_if_no_docstring: false
            heading_level: 2

markdown_extensions:
  - admonition
  - attr_list
  - tables
  - toc:
      permalink: true
  - pymdownx.details
  - pymdownx.superfences
  - pymdownx.highlight:
      use_pygments: true
  - pymdownx.inlinehilite

validation:
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn

nav:
  - Home: index.md
  - Getting started: getting-started.md
  - User guide:
      - Audits: guide/audits.md
      - Attacks: guide/attacks.md
      - Defenses: guide/defenses.md
      - Detection: guide/detection.md
      - Games and adapters: guide/games.md
      - Policies and loaders: guide/policies.md
      - Specs: guide/specs.md
      - The report: guide/report.md
      - Running on a cluster: guide/cluster.md
      - Scripting: guide/scripting.md
      - The zoo: guide/zoo.md
      - Bring your own agent: guide/bring-your-own-agent.md
      - gym_compete games: guide/gym-compete.md
      - Adding a defense: guide/adding-a-defense.md
      - Security model: guide/security.md
      - Run directories: guide/run-directories.md
  - Experiments:
      - experiments/index.md
      - Does the explanation help?: experiments/guided.md
      - The attack portfolio: experiments/portfolio.md
      - Defense and population defense: experiments/defense.md
      - "PSRO against PFSP": experiments/psro.md
      - Detection: experiments/detection.md
      - "MuJoCo: You Shall Not Pass": experiments/mujoco-campaign.md
      - Connect four: experiments/connect-four.md
      - "The zoo campaign": experiments/zoo-campaign.md
      - "Zoo fidelity": experiments/zoo-fidelity.md
      - "Exact best response": experiments/exact-best-response.md
      - "Detection on held-out players": experiments/detection-held-out.md
      - Speed: experiments/benchmarks.md
  - API reference:
      - api/index.md
      - robustrl (top level): api/robustrl.md
      - Specs: api/specs.md
      - Results: api/results.md
      - Errors: api/errors.md
      - Games: api/games.md
      - Policies: api/policies.md
      - Evaluation: api/evaluation.md
      - PPO: api/rl.md
      - Attacks: api/attacks.md
      - Defenses: api/defenses.md
      - Detection: api/detection.md
