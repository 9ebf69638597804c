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
    - sphinx.ext.autodoc
    - sphinx.ext.autosummary
    - sphinx.ext.napoleon
  local_extensions:
    dynlcd_sphinx: book/_ext
  config:
    # book/_static is staged with book/ (dynlcd.book.stage_sources)
    html_static_path: [book/_static]
    html_css_files: [dynlcd.css]
    bibtex_reference_style: author_year
    nb_merge_streams: true
    nb_render_markdown_format: myst
    suppress_warnings: ["mystnb.unknown_mime_type"]
    # API page (book/api.md): numpydoc docstrings through napoleon. Signatures
    # carry no annotations (the docstrings give shapes and dtypes). A type in a
    # Parameters/Attributes entry ("ndarray, shape (N, 2), float64") is not a
    # class name, so only py:class targets under dynlcd are nitpicked. A bare
    # :attr:`name` is an instance attribute set in __init__ (autodoc has no
    # entry for it) and is not nitpicked either; every :func:, :meth:, :mod:
    # and qualified :attr: reference must resolve, except into private modules
    # (dynlcd._presets, ...), which the API page does not list.
    autodoc_typehints: none
    autodoc_member_order: bysource
    autodoc_preserve_defaults: true
    autosummary_generate: false
    napoleon_google_docstring: false
    napoleon_numpy_docstring: true
    napoleon_use_param: false
    napoleon_use_rtype: false
    napoleon_use_ivar: true
    nitpick_ignore_regex:
      - ["py:class", "(?!dynlcd\\.).*"]
      - ["py:attr", "[A-Za-z_][A-Za-z0-9_]*"]
      - ["py:.*", "dynlcd(\\.[A-Za-z0-9]\\w*)*\\._\\w+(\\..*)?"]
      - ["py:.*", "(np|numpy|scipy|torch|nn|cv2|sklearn|matplotlib|plt|cvxpy|pathlib|os|collections|typing|tqdm|papermill|yaml)\\..*"]
