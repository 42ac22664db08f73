"""The documentation's links: every relative link of README.md and docs/ names a file that exists and, for a
markdown file, a heading it has (GitHub's anchors)."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent
LINK = re.compile(r"\[[^\]]*\]\(([^)\s]+)\)")  # [text](target) and ![alt](target)
FENCE = re.compile(r"^```.*?^```", re.S | re.M)


def anchors(markdown: str) -> set[str]:
    """GitHub's anchors of a markdown file's headings: lower case, punctuation dropped, spaces to hyphens, a
    repeated heading numbered ``-1``, ``-2``, ..."""
    found: set[str] = set()
    seen: dict[str, int] = {}
    for line in FENCE.sub("", markdown).splitlines():
        heading = re.match(r"^#{1,6}\s+(.*?)\s*#*\s*$", line)
        if heading:
            slug = re.sub(r"[^\w\- ]", "", heading.group(1).lower()).replace(" ", "-")
            count = seen.get(slug, 0)
            seen[slug] = count + 1
            found.add(slug if count == 0 else f"{slug}-{count}")
    return found


def broken_links(page: Path) -> list[str]:
    """The relative links of ``page`` (outside code blocks) whose file or heading does not exist."""
    broken = []
    for target in LINK.findall(FENCE.sub("", page.read_text())):
        if re.match(r"^[a-z][a-z0-9+.-]*:", target):  # https:, mailto:, ...
            continue
        path, _, anchor = target.partition("#")
        destination = page if not path else page.parent / path
        if not destination.exists():
            broken.append(f"{target} (no such file)")
        elif anchor and destination.suffix == ".md" and anchor not in anchors(destination.read_text()):
            broken.append(f"{target} (no such heading in {destination.name})")
    return broken


PAGES = [REPO / "README.md", *sorted((REPO / "docs").rglob("*.md"))]


@pytest.mark.parametrize("page", PAGES, ids=[str(page.relative_to(REPO)) for page in PAGES])
def test_every_relative_link_resolves(page):
    assert broken_links(page) == []


def test_a_broken_link_or_heading_is_found(tmp_path):
    (tmp_path / "other.md").write_text("# Other page\n\n## The `tap-rate` limit: k\n\n## Again\n\n## Again\n")
    page = tmp_path / "page.md"
    page.write_text(
        "[ok](other.md#the-tap-rate-limit-k) [ok](other.md#again-1) [ok](#top) [web](https://x.org/a)\n"
        "# Top\n[gone](missing.md) [bad](other.md#nowhere)\n```\n[in code](not-checked.md)\n```\n"
    )
    assert broken_links(page) == ["missing.md (no such file)", "other.md#nowhere (no such heading in other.md)"]


# ---- the commands of the docs' shell blocks: each names a module that exists and parses its arguments

TEMPLATE = re.compile(r"<|\.\.\.|\$|\[|RESULTS_DIR")  # a synopsis or a line with placeholders: not a command


def shell_blocks(markdown: str) -> list[str]:
    """The bodies of a page's fenced blocks tagged ``bash`` or ``sh``, or untagged, fences read in order."""
    blocks, body, language = [], None, ""
    for line in markdown.splitlines():
        if line.startswith("```"):
            if body is None:
                body, language = [], line[3:].strip()
            else:
                if language in ("", "bash", "sh"):
                    blocks.append("\n".join(body) + "\n")
                body = None
        elif body is not None:
            body.append(line)
    return blocks


def documented_commands() -> list[tuple[str, str, str]]:
    """``(page, module, arguments)`` of every ``python -m MODULE ...`` line of a shell block (continuations
    joined, comments dropped), placeholders left out."""
    found = []
    for page in PAGES:
        for body in shell_blocks(page.read_text()):
            for line in re.sub(r"\\\n\s*", " ", body).splitlines():
                match = re.search(r"python -m ([\w.]+)(.*)", re.split(r"\s#\s", line)[0])
                if match and not TEMPLATE.search(match.group(2)) and not match.group(1).endswith("."):
                    found.append((str(page.relative_to(REPO)), match.group(1), match.group(2).strip()))
    return found


class Parsed(Exception):
    """Raised by the patched parser once the command line is parsed: nothing runs."""


COMMANDS = documented_commands()


@pytest.mark.parametrize(
    "page, module, arguments", COMMANDS, ids=[f"{page}:{module}:{k}" for k, (page, module, _) in enumerate(COMMANDS)]
)
def test_every_documented_command_parses(page, module, arguments, monkeypatch):
    """The module exists and its own parser takes the arguments (a renamed module or option fails here); the
    command itself does not run (its budget is a campaign's)."""
    import argparse
    import runpy
    import shlex
    import sys

    def parse(self, args=None, namespace=None):
        raise Parsed(original(self, args, namespace))

    original = argparse.ArgumentParser.parse_args
    monkeypatch.setattr(argparse.ArgumentParser, "parse_args", parse)
    monkeypatch.setattr(sys, "argv", [module, *shlex.split(arguments)])
    monkeypatch.syspath_prepend(str(REPO))
    with pytest.raises(Parsed):
        runpy.run_module(module, run_name="__main__", alter_sys=True)


def test_the_documented_commands_are_found_and_a_stale_one_fails(monkeypatch):
    modules = {module for _, module, _ in COMMANDS}
    assert {"benchmarks.compare", "benchmarks.report", "sb3_intsac.train", "benchmarks.probes.feeder_cost"} <= modules
    assert len(COMMANDS) > 80
    with pytest.raises(ImportError):  # a module that moved
        test_every_documented_command_parses("x.md", "benchmarks.feeder_cost", "--out x.json", monkeypatch)
    with pytest.raises(SystemExit):  # an option that does not exist
        test_every_documented_command_parses("x.md", "benchmarks.report", "--no-such-option", monkeypatch)
