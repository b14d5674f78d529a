site_name: slider-chain
site_url: https://slider-chain.github.io/slider-chain/
site_description: >-
  Event-driven simulator of a frictional slider chain on an incline under cyclic thermal
  dilation, with Gymnasium environments and stable-baselines3 agents.
docs_dir: docs
site_dir: site
use_directory_urls: true
strict: true

# docs/hooks.py generates, at every build: the API reference (one page per public module of
# slider_env and slider_chain_agents, and its nav section, appended below), the architecture
# table (from tests/test_architecture.py's LAYERS), the constructor arguments of each env id
# (from slider_env/envs/registration.py), the store format (the module docstrings of
# slider_env/sweep/store/), the reproduction report pages (from examples/reproduction*/) and the
# copies of every figure of agents/results/ and examples/reproduction*/. A missing source file
# becomes one line on its page. Nothing is written into the repository. `make docs` builds into
# site/ (git-ignored); tests/test_docs.py builds into a temporary directory.
hooks:
  - docs/hooks.py

exclude_docs: |
  /*.py
  __pycache__/

validation:
  nav:
    omitted_files: warn
    not_found: warn
    absolute_links: warn
  links:
    not_found: warn
    absolute_links: warn
    unrecognized_links: warn
    anchors: warn

theme:
  name: material
  # self-contained: no web fonts, nothing loaded from outside the site
  font: false
  features:
    - navigation.sections
    - navigation.indexes
    - navigation.top
    - toc.follow
    - search.highlight
    - content.code.copy
  palette:
    - scheme: default
      toggle:
        icon: material/brightness-7
        name: Dark mode
    - scheme: slate
      toggle:
        icon: material/brightness-4
        name: Light mode

extra:
  generator: false

markdown_extensions:
  - abbr
  - admonition
  - attr_list
  - def_list
  - footnotes
  - tables
  - toc:
      permalink: true
  - pymdownx.details
  - pymdownx.superfences
  - pymdownx.highlight:
      anchor_linenums: false
  - pymdownx.inlinehilite
  # Includes of result files (paths from the repository root: docs/hooks.py pins base_path to
  # it, whatever the working directory) and replaces an include of a missing file by one line
  # saying so, before snippets runs.
  - pymdownx.snippets:
      base_path: ["."]
      check_paths: true

plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: ["."]
          options:
            # docs/griffe_markdown.py: the few plain-text patterns of the docstrings that are
            # Markdown syntax (a line starting with ">", a flush doctest, a hanging "- ", the star
            # of 2A*, a token such as <v_g>) are kept as text
            extensions:
              - docs/griffe_markdown.py:FreeTextDocstrings
            # The project's docstrings are mostly free text (rst-ish ``code``, "Args: ..." lines,
            # CartPole-style "## Description" sections), rendered as Markdown; the few Google-style
            # blocks ("Args:" / "Attributes:" alone on a line, then "name: text" lines) become
            # tables. Free text builds without warnings in this style too; if a docstring ever
            # breaks the strict build here, docstring_style: null renders everything as text.
            docstring_style: google
            docstring_options:
              warn_unknown_params: false
              warn_missing_types: false
            show_root_heading: true
            show_root_full_path: true
            heading_level: 1
            show_source: false
            show_submodules: false
            members_order: source
            show_signature_annotations: true
            separate_signature: true
            line_length: 100
            show_if_no_docstring: false
            filters: ["!^_"]
            show_symbol_type_heading: true
            show_symbol_type_toc: true

nav:
  - Home: index.md
  - The model: model.md
  - Solvers and their versions: solvers.md
  - Environments:
      - envs/index.md
      - SliderChain-v0: envs/SliderChain-v0.md
      - SliderChainPosition-v0: envs/SliderChainPosition-v0.md
      - SliderChainRandom-v0: envs/SliderChainRandom-v0.md
      - SliderChainRandomPosition-v0: envs/SliderChainRandomPosition-v0.md
      - SliderChainRandom-v1: envs/SliderChainRandom-v1.md
      - SliderChainRandomPosition-v1: envs/SliderChainRandomPosition-v1.md
      - Randomised chains: envs/randomised.md
  - Benchmark:
      - benchmark/index.md
      - Leaderboard: benchmark/leaderboard.md
  - Sweeps and the store: store.md
  - Reproduction of the paper:
      - reproduction/index.md
      - Full report: reproduction/full/index.md
      - Quick report: reproduction/quick/index.md
  - Results:
      - results/index.md
      - Agents on the paper's chain: results/paper-chain.md
      - Agents on randomised chains: results/randomised.md
      - Hyperparameters: results/hyperparameters.md
      - Benchmarks: results/benchmarks.md
      - All result files: results/files.md
  - Reliability: reliability.md
  - Architecture: architecture.md
  - Design notes and history: design-notes.md
  # "API reference" is appended by docs/hooks.py
