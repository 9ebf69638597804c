"""Local Sphinx fixes for the book, so pages load without console errors.

- sphinx-thebe (pulled in by jupyter-book) adds its inline configuration
  script twice to notebook pages ("Identifier 'THEBE_JS_URL' has already been
  declared"): drop exact duplicates from each page's script list after every
  other extension ran.
- pydata-sphinx-theme reads the colour mode from localStorage and logs
  "Got invalid theme mode" for a first-time visitor, whose storage is empty:
  default the mode to "auto" before the theme's deferred script runs.
"""

_DEFAULT_MODE = "if (!document.documentElement.dataset.mode) { document.documentElement.dataset.mode = 'auto'; }"


def _key(js):
    attrs = getattr(js, "attributes", {}) or {}
    return (getattr(js, "filename", None) or None, getattr(js, "priority", None), tuple(sorted((k, str(v)) for k, v in attrs.items())))


def _dedup_scripts(app, pagename, templatename, context, doctree):
    scripts = context.get("script_files")
    if not scripts:
        return
    seen, unique = set(), []
    for js in scripts:
        k = _key(js)
        if k not in seen:
            seen.add(k)
            unique.append(js)
    context["script_files"] = unique


def setup(app):
    app.add_js_file(None, body=_DEFAULT_MODE, priority=1)
    app.connect("html-page-context", _dedup_scripts, priority=900)
    return {"parallel_read_safe": True, "parallel_write_safe": True}
