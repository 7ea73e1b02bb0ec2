"""The manual: `make docs`'s build passes with --strict (a broken link, anchor or reference fails it), every
command-line option the argparse parsers define is in the built CLI reference, every public API name
(`api.__all__`) is in the built API reference, and the README's links into docs/ lead to pages that exist.
One build into a temporary folder (a few seconds), shared by the module's tests."""

import argparse
import html
import os
import re
import subprocess
import sys
import types

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, os.path.join(ROOT, "docs", "hooks"))
import cli_reference  # noqa: E402  (docs/hooks is not a package)


@pytest.fixture(scope="module")
def site(tmp_path_factory):
    out = tmp_path_factory.mktemp("site")
    run = subprocess.run(
        [sys.executable, "-m", "mkdocs", "build", "--strict", "--quiet", "--site-dir", str(out)],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert run.returncode == 0, "make docs --strict failed:\n" + run.stdout + run.stderr
    return out


def _page(site, name):
    with open(os.path.join(site, name, "index.html"), encoding="utf-8") as f:
        return html.unescape(f.read())


def _options():
    """(command, option string) for every option and positional a user can pass, walked from the parsers."""
    found = []
    for name, sub, _ in cli_reference.subcommands(cli_reference.parser()):
        for action in cli_reference.visible(sub):
            strings = action.option_strings or [action.metavar or action.dest]
            if isinstance(action, argparse.BooleanOptionalAction):
                assert any(s.startswith("--no-") for s in strings)
            found += [(name, s) for s in strings]
    return found


def test_the_parsers_are_walked():
    options = _options()
    commands = {c for c, _ in options}
    assert {"demo", "bench", "bench-build", "batch", "library", "stress", "fuzz"} <= commands
    assert {("batch", o) for o in ("--scheduler", "--chunk", "--retries", "--device", "--max-cone-px")} <= set(options)
    assert ("library", "--allow-path") in options and ("library", "--max-image-mb") in options
    assert ("batch", "--shadow-steps") in options and ("library", "--no-pack") in options
    assert ("batch", "--no-invert") in options  # BooleanOptionalAction's negative form
    assert not [o for o in options if o[1] == "--copy-of"], "argparse.SUPPRESS options are internal"


def test_every_cli_option_is_in_the_built_reference(site):
    page = _page(site, "reference/cli")
    sections = re.split(r'<h3 id="[^"]*">', page)
    by_command = {}
    for section in sections[1:]:
        title = re.match(r"<code>([\w-]+)</code>", section)
        if title:
            by_command[title.group(1)] = section
    missing = [(c, o) for c, o in _options() if c not in by_command or "<code>" + o not in by_command[c]]
    assert not missing, "options missing from docs/reference/cli.md: {}".format(missing)


def test_every_public_api_name_is_in_the_built_reference(site):
    from parallax_addon import api

    page = _page(site, "reference/api")
    missing = []
    for name in api.__all__:
        value = getattr(api, name)
        if isinstance(value, types.ModuleType):  # a module: its members are listed
            anchors = ['id="{}.'.format(value.__name__)]
        else:  # in the api's listing, or under the module that defines it
            anchors = ['id="parallax_addon.api.{}"'.format(name)]
            if callable(value) and getattr(value, "__module__", None):
                anchors.append('id="{}.{}"'.format(value.__module__, value.__name__))
        if not any(a in page for a in anchors):
            missing.append(name)
    assert not missing, "api.__all__ names missing from docs/reference/api.md: {}".format(missing)


def test_readme_links_into_the_manual_exist():
    with open(os.path.join(ROOT, "README.md"), encoding="utf-8") as f:
        readme = f.read()
    links = [t for t in re.findall(r"\]\(([^)#\s]+)(?:#[^)]*)?\)", readme) if "://" not in t]
    assert [t for t in links if t.startswith("docs/")], "the README links into the manual"
    assert not [t for t in links if not os.path.exists(os.path.join(ROOT, t))]
