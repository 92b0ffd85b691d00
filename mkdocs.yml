site_name: twsbr-gym
site_description: A two-wheeled self-balancing robot for control research and RL
docs_dir: docs
site_dir: build/site
strict: true
theme:
  name: material
  features:
    - navigation.sections
    - content.code.copy
    - toc.integrate  # the page's contents in the left column: the text column is wide enough for the tables
plugins:
  - search
  - mkdocstrings:
      handlers:
        python:
          paths: [.]
          options:
            show_source: false
            docstring_style: sphinx
            show_root_heading: true
            heading_level: 2
markdown_extensions:
  - tables
  - admonition
  - attr_list
  - md_in_html
  - pymdownx.arithmatex:
      generic: true
  - toc:
      permalink: true
nav:
  - Home: index.md
  - The model: model.md
  - The environment: env.md
  - The command line: cli.md
  - Controllers: controllers.md
  - Tuners: tuners.md
  - Metrics and fitness: metrics.md
  - Robustness: robustness.md
  - Evaluate your own controller: evaluate.md
  - Leaderboard: leaderboard.md
  - The study: study.md
  - Results: results/report.md
  - RL baselines: ppo.md
  - Benchmarks: benchmarks.md
  - Architecture: architecture.md
  - API:
      - twsbr_gym: api/twsbr_gym.md
      - controllers: api/controllers.md
      - tuners: api/tuners.md
extra_javascript:  # KaTeX (MIT, docs/assets/katex/LICENSE) is served from the site itself: it renders offline
  - assets/katex/katex.min.js
  - assets/katex/contrib/auto-render.min.js
  - assets/katex-init.js
extra_css:
  - assets/katex/katex.min.css
  - assets/tables.css
exclude_docs: |
  make_response.py
  make_animation.py
  examples/
