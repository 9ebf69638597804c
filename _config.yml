# Jupyter Book 1.x configuration. Notebooks are executed by papermill
# (`dynlcd book execute`) and rendered here without re-execution.
title: "dynlcd: loop-closure detection, reproduced"
author: the dynlcd developers
copyright: "2026"
only_build_toc_files: true
exclude_patterns: [_build, .venv, "**.ipynb_checkpoints", "**/*.partial.ipynb", "**/*.failed.ipynb"]

execute:
  execute_notebooks: "off"

bibtex_bibfiles:
  - book/references.bib

parse:
  myst_enable_extensions:
    - dollarmath
    - amsmath
    - colon_fence
    - deflist

html:
  use_repository_button: false
  home_page_in_navbar: true

latex:
  latex_documents:
    targetname: dynlcd.tex

sphinx:
  extra_extensions:
    - sphinx-mathjax-offline
  local_extensions:
    dynlcd_sphinx: book/_ext
  config:
    bibtex_reference_style: author_year
    nb_merge_streams: true
    nb_render_markdown_format: myst
    suppress_warnings: ["mystnb.unknown_mime_type"]
