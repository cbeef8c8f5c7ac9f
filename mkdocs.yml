# The safeopt documentation site: the narrative pages of docs/ and an API reference generated from the
# docstrings (tools/docs_site.py writes one page per public package). Build: mkdocs build --strict
site_name: safeopt
site_description: Certified safe imitation learning
docs_dir: docs

theme:
  name: material
  features:
    - navigation.sections
    - navigation.top
    - content.code.copy

hooks:
  - tools/docs_site.py

markdown_extensions:
  - admonition
  - tables
  - toc:
      permalink: true
  - pymdownx.superfences
  - pymdownx.highlight

plugins:
  - search
  - autorefs
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [.]
          options:
            docstring_style: numpy
            extensions:
              - tools/griffe_sphinx_roles.py:SphinxRoles
            filters: public
            members_order: source
            show_source: false
            show_signature_annotations: true
            separate_signature: true
            show_symbol_type_heading: true
            show_symbol_type_toc: true
            heading_level: 2
            merge_init_into_class: true
            show_if_no_docstring: true

validation:
  omitted_files: info
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn

nav:
  - Home: index.md
  - Guide:
      - Architecture: architecture.md
      - MDP core: mdp.md
      - Imitation: imitation.md
      - Safety: safety.md
      - Merging: merging.md
      - QP safety filter: qp_filter.md
      - Theorems: theorems.md
      - Proofs: proofs/README.md
  - API reference:
      - safeopt.errors: api/safeopt.errors.md
      - safeopt.solvers: api/safeopt.solvers.md
      - safeopt.solvers.qp2: api/safeopt.solvers.qp2.md
      - safeopt.mdp: api/safeopt.mdp.md
      - safeopt.envs: api/safeopt.envs.md
      - safeopt.imitation: api/safeopt.imitation.md
      - safeopt.safety: api/safeopt.safety.md
      - safeopt.merge: api/safeopt.merge.md
      - safeopt.merge.filters: api/safeopt.merge.filters.md
      - safeopt.merge.filters.qp: api/safeopt.merge.filters.qp.md
      - safeopt.merge.world: api/safeopt.merge.world.md
      - safeopt.persistence: api/safeopt.persistence.md
      - safeopt.sweep: api/safeopt.sweep.md
      - safeopt.experiments: api/safeopt.experiments.md
