# The qirl-torch docs site: `pip install -e ".[docs]" && mkdocs serve` (or `mkdocs build --strict`,
# as CI does in tests/test_docs_site.py; output in site/, which git ignores).
site_name: qirl-torch
site_description: Quantum-inspired reinforcement learning (Dong et al. 2012) in PyTorch
docs_dir: docs
site_dir: site
strict: true
# docs/_ext/ holds the build's own code (a griffe extension), not pages.
exclude_docs: |
  /_ext/

theme:
  name: material
  features:
    - navigation.sections
    - navigation.top
    - content.code.copy
    - search.highlight
  palette:
    - scheme: default
      toggle:
        icon: material/brightness-7
        name: dark mode
    - scheme: slate
      toggle:
        icon: material/brightness-4
        name: light mode

markdown_extensions:
  - admonition
  - attr_list
  - footnotes
  - tables
  - toc:
      permalink: true
  - pymdownx.superfences
  - pymdownx.highlight
  - pymdownx.inlinehilite
  - pymdownx.details

# Link checks, stricter than mkdocs' defaults (which report most of these as info only): with
# --strict each is an error. A page left out of the nav, a link or image whose file is not in
# docs/ (e.g. ../examples/x.py: write such paths as code, `examples/x.py`), an #anchor that no
# heading defines, an absolute /path, a link mkdocs cannot interpret.
validation:
  nav:
    omitted_files: warn
    not_found: warn
    absolute_links: warn
  links:
    not_found: warn
    anchors: warn
    absolute_links: warn
    unrecognized_links: warn

plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          # qirl_envs lives in envs/ (setuptools package-dir); griffe finds packages by their folder
          # name, so docs/_ext/src/qirl_envs is a symlink to ../../../envs, read statically
          # (without it griffe imports qirl_envs and inspects it, importing TorchRL: ~10 s).
          paths: [docs/_ext/src, .]
          options:
            # Sphinx roles (:func:`x`) in the docstrings become links (see the file).
            extensions:
              - docs/_ext/sphinx_roles.py:SphinxRoles
            docstring_style: google
            docstring_options:
              # The docstrings give types in the signature, not again in the text.
              warn_missing_types: false
              # "phi1, phi2: ..." documents two parameters in one entry, a convention of this
              # code that griffe does not know; tests/test_docs_site.py checks instead that every
              # name in such an entry is a parameter of the signature.
              warn_unknown_params: false
              # Returns sections are prose (often a tuple described in one sentence), not
              # "name: description" items.
              returns_multiple_items: false
              returns_named_value: false
            show_source: false
            show_root_heading: true
            show_root_full_path: true
            show_signature_annotations: true
            separate_signature: true
            members_order: source
            filters: ["!^_"]
            merge_init_into_class: true
            show_if_no_docstring: false
            heading_level: 2

nav:
  - Home: index.md
  - The algorithm:
      - The QiRL algorithm: algorithm.md
      - Phase matching: phase-matching.md
      - The 58-state graph: markov58-graph.md
  - Results:
      - The 58-state chain (Figs. 3-4): results-markov58.md
      - Robustness study: results-robustness.md
      - Standard tabular tasks: results-standard-tasks.md
      - Grid-world navigation (Figs. 6-7): results-navigation.md
      - Office corridor (Fig. 9): results-navigation-corridor.md
  - Guides:
      - The qirl command: cli.md
      - TorchRL: torchrl.md
      - Environments: envs.md
      - Neural QiRL: neural.md
      - "Neural QiRL: the record of runs": neural_record.md
      - Benchmarks: benchmarks.md
      - Validation: validation.md
      - Native kernel cache: native-cache.md
  - API reference:
      - qirl_torch: api/qirl_torch.md
      - Configurations: api/configs.md
      - Learner: api/learner.md
      - Judged-action QiRL: api/judged.md
      - Phase matching: api/phase_matching.md
      - Operator: api/operator.md
      - Evaluation: api/evaluation.md
      - TorchRL modules: api/torchrl.md
      - Neural: api/neural.md
      - Studies and runners: api/runners.md
      - qirl_envs: api/qirl_envs.md
      - Backends and internals: api/internals.md
