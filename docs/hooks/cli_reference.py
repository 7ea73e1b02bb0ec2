"""Generate the CLI reference from the argparse definitions, so that no option can be missing from it.

`python docs/hooks/cli_reference.py` prints the Markdown; as an MkDocs hook it replaces the marker
`<!-- cli-reference -->` in a page with it. tests/test_docs.py walks the same parsers."""

import argparse
import sys

MARKER = "<!-- cli-reference -->"


def parser():
    from parallax_addon.__main__ import build_parser

    return build_parser()


def subcommands(root):
    """(name, parser) of every subcommand, in the order the command line defines them."""
    for action in root._actions:
        if isinstance(action, argparse._SubParsersAction):
            helps = {a.dest: a.help for a in action._choices_actions}
            return [(name, sub, helps.get(name, "")) for name, sub in action.choices.items()]
    return []


def visible(sub):
    """The options and positionals a user may pass (argparse.SUPPRESS hides internal ones)."""
    return [a for a in sub._actions if a.help is not argparse.SUPPRESS and not isinstance(a, argparse._HelpAction)]


def _flags(action):
    if not action.option_strings:
        return "`{}`".format(action.metavar or action.dest)
    flags = list(action.option_strings)
    if isinstance(action, argparse.BooleanOptionalAction):
        flags = [f for f in flags if not f.startswith("--no-")]
        return "`{}` / `--no-{}`".format(flags[0], flags[0][2:])
    takes = action.nargs != 0
    arg = " " + (action.metavar or action.dest.upper()) if takes else ""
    return ", ".join("`{}{}`".format(f, arg) for f in flags)


def _cell(text):
    return str(text).replace("|", "\\|").replace("\n", " ")


def _row(action):
    notes = []
    if action.choices:
        notes.append("one of " + ", ".join("`{}`".format(c) for c in action.choices))
    if action.required and action.option_strings:
        notes.append("required")
    if action.default not in (None, False, argparse.SUPPRESS) and action.nargs != 0:
        notes.append("default `{}`".format(action.default))
    if isinstance(action, argparse._AppendAction):
        notes.append("repeatable")
    return "| {} | {} | {} |".format(_flags(action), _cell(action.help or ""), _cell("; ".join(notes)))


def markdown():
    root = parser()
    out = [
        "Generated from the argparse definitions (`parallax_addon/__main__.py`, `parallax_addon/tools/`)"
        " each time the manual is built.",
        "",
    ]
    for name, sub, helptext in subcommands(root):
        out += ["### `{}`".format(name), "", _cell(helptext), ""]
        out += ["```text", sub.format_usage().strip().replace("usage: ", "", 1), "```", ""]
        out += ["| option | meaning | values |", "|---|---|---|"]
        out += [_row(a) for a in visible(sub)]
        out.append("")
    return "\n".join(out)


def on_page_markdown(markdown_text, page, config, files):  # the MkDocs hook
    if MARKER in markdown_text:
        return markdown_text.replace(MARKER, markdown())
    return markdown_text


if __name__ == "__main__":
    sys.stdout.write(markdown())
