"""Generate the manual's test page from the test modules' docstrings (read with ast: nothing is imported),
so the figures live next to the assertions that check them. As an MkDocs hook it replaces the marker
`<!-- tests-reference -->` in a page."""

import ast
import glob
import os

MARKER = "<!-- tests-reference -->"
ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def modules():
    """(path relative to the repository, docstring) of every test module, tests/ first, then tests/ui/."""
    paths = sorted(glob.glob(os.path.join(ROOT, "tests", "test_*.py")))
    paths += sorted(glob.glob(os.path.join(ROOT, "tests", "ui", "test_*.py")))
    for path in paths:
        with open(path, encoding="utf-8") as f:
            doc = ast.get_docstring(ast.parse(f.read()))
        yield os.path.relpath(path, ROOT), doc or "(no module docstring)"


def markdown():
    return "\n".join("## `{}`\n\n{}\n".format(path, doc) for path, doc in modules())


def on_page_markdown(markdown_text, page, config, files):  # the MkDocs hook
    if MARKER in markdown_text:
        return markdown_text.replace(MARKER, markdown())
    return markdown_text
