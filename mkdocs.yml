site_name: twsbr-gym
site_description: A two-wheeled self-balancing robot for control research and RL
repo_url: https://github.com/twsbr-gym/twsbr-gym
docs_dir: docs
site_dir: build/site
strict: true
theme:
  name: material
  features:
    - navigation.sections
    - content.code.copy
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
  - toc:
      permalink: true
nav:
  - Home: index.md
  - The model: model.md
  - The environment: env.md
  - Controllers: controllers.md
  - Tuners: tuners.md
  - Metrics and fitness: metrics.md
  - Robustness: robustness.md
  - Evaluate your own controller: evaluate.md
  - Leaderboard: leaderboard.md
  - The study: study.md
  - Results: results/report.md
  - PPO baseline: ppo.md
  - Benchmarks: benchmarks.md
  - Architecture: architecture.md
  - API:
      - twsbr_gym: api/twsbr_gym.md
      - controllers: api/controllers.md
      - tuners: api/tuners.md
exclude_docs: |
  make_response.py
  examples/
