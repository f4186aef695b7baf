"""The documentation is a front door that leads somewhere (issue #20, item 6): the README is
short, every relative link of the README and docs/ (parsed by markdown-it-py, the CommonMark
parser) reaches a file of the repository and, with a #fragment, a heading of it; nothing
in the repository cites a file outside it."""
import os
import re
import subprocess

import pytest

from ros_helpers import REPO

markdown_it = pytest.importorskip("markdown_it")

README_MAX_LINES = 250


def _documents():
    docs = [os.path.join(REPO, "README.md"), os.path.join(REPO, "REPRODUCTION.md"),
            os.path.join(REPO, "STUDIES.md")]
    docs += sorted(os.path.join(REPO, "docs", f) for f in os.listdir(os.path.join(REPO, "docs"))
                   if f.endswith(".md"))
    return docs


def _tokens(text):
    def walk(tokens):
        for t in tokens:
            yield t
            if t.children:
                yield from walk(t.children)
    return list(walk(markdown_it.MarkdownIt("commonmark").enable("table").parse(text)))


def slug(heading):
    """GitHub's anchor of a heading: lower case, punctuation but '-' and '_' dropped,
    spaces to '-'."""
    s = heading.strip().lower()
    s = re.sub(r"[^\w\- ]", "", s)
    return s.replace(" ", "-")


def anchors(path):
    tokens = _tokens(open(path).read())
    out = set()
    for i, t in enumerate(tokens):
        if t.type == "heading_open":
            out.add(slug(tokens[i + 1].content))
    return out


def links(path):
    """(target, fragment) of every link and image of a Markdown file."""
    for t in _tokens(open(path).read()):
        if t.type in ("link_open", "image"):
            href = t.attrGet("href") if t.type == "link_open" else t.attrGet("src")
            yield href


def test_readme_is_a_front_door():
    with open(os.path.join(REPO, "README.md")) as fh:
        lines = fh.read().splitlines()
    assert len(lines) <= README_MAX_LINES, len(lines)
    text = "\n".join(lines)
    for doc in ("docs/model.md", "docs/ros_interface.md", "docs/failure_behaviour.md",
                "docs/recording.md", "docs/benchmarks.md", "docs/tests.md"):
        assert f"]({doc})" in text, f"the README's table of contents lacks {doc}"
    assert "make glide" in text and "make test" in text


def broken_links(doc, root=REPO):
    """The relative links of ``doc`` that reach no file under ``root``, or no heading of it."""
    bad = []
    for href in links(doc):
        if re.match(r"^[a-z][a-z0-9+.-]*:", href):  # http:, https:, mailto:
            continue
        target, _, fragment = href.partition("#")
        path = os.path.normpath(os.path.join(os.path.dirname(doc), target)) if target else doc
        if not path.startswith(str(root) + os.sep) or not os.path.exists(path):
            bad.append(f"{href}: no such file in the repository")
        elif fragment and path.endswith(".md") and fragment not in anchors(path):
            bad.append(f"{href}: no heading #{fragment} in {os.path.relpath(path, root)}")
    return bad


@pytest.mark.parametrize("doc", _documents(), ids=lambda p: os.path.relpath(p, REPO))
def test_every_relative_link_reaches_a_file_and_heading(doc):
    assert broken_links(doc) == []


def test_the_link_check_can_fail(tmp_path):
    """A link out of the repository, to a missing file and to a missing heading are all
    reported; a good one is not."""
    assert slug("Quickstart: the ROS 2 nodes") == "quickstart-the-ros-2-nodes"
    repo = tmp_path / "repo"
    repo.mkdir()
    (repo / "a.md").write_text("# Frames and signs (the one convention)\n")
    doc = repo / "x.md"
    doc.write_text("[a](../shared/MODEL_NOTES.md) [b](a.md#nowhere) [c](missing.md) "
                   "[d](a.md#frames-and-signs-the-one-convention) "
                   "![e](https://example.org/e.png)\n")
    assert broken_links(str(doc), repo) == [
        "../shared/MODEL_NOTES.md: no such file in the repository",
        "a.md#nowhere: no heading #nowhere in a.md",
        "missing.md: no such file in the repository"]


def test_nothing_in_the_repository_cites_a_file_outside_it():
    """No tracked file names ../shared/ (the machines' shared folder that users do not have)."""
    files = subprocess.run(["git", "ls-files"], cwd=REPO, capture_output=True, text=True,
                           check=True).stdout.split()
    bad = []
    for f in files:
        path = os.path.join(REPO, f)
        if f.startswith("bags/") or not os.path.isfile(path) or os.path.getsize(path) > 2e6:
            continue
        try:
            text = open(path, encoding="utf-8").read()
        except UnicodeDecodeError:
            continue
        if "../shared/" in text and f != "test/test_docs.py":
            bad.append(f)
    assert not bad, bad
