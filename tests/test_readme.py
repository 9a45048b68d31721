"""The README as a front page: its quick start runs as written, its links resolve, and its set-up and test
commands are the ones CI runs."""

from __future__ import annotations

import re
from pathlib import Path

import pytest
import torch

from conftest import ROOT

README = ROOT / "README.md"
PAGES = [README, *sorted((ROOT / "docs").glob("*.md"))]
SETUP = 'python3 -m venv .venv && . .venv/bin/activate && pip install -e ".[dev]"'
TEST = "ruff check . && python -m pytest"


def section(text: str, heading: str) -> str:
    """The text under ``## heading`` up to the next heading of the same or a higher level."""
    m = re.search(rf"^(#+) {re.escape(heading)}\s*$", text, re.M)
    assert m, f"README has no heading {heading!r}"
    level = len(m.group(1))
    rest = text[m.end() :]
    end = re.search(rf"^#{{1,{level}}} ", rest, re.M)
    return rest[: end.start()] if end else rest


def fenced(text: str, lang: str) -> list[str]:
    return re.findall(rf"^```{lang}\n(.*?)^```", text, re.M | re.S)


def test_quick_start_runs_as_written(tmp_path, monkeypatch):
    blocks = fenced(section(README.read_text(), "Quick start"), "python")
    assert len(blocks) == 1, "one python block under 'Quick start'"
    code = blocks[0]
    assert "/path/to" not in code
    # The block runs unchanged (in this process, from a working directory outside the repository); then
    # its comments are checked against what it made.
    script = code.replace("td = env.reset()", "td = env.reset(); td_obs_shape = td['observation'].shape", 1)
    assert script != code, "the quick start resets the env as 'td = env.reset()'"
    monkeypatch.chdir(tmp_path)
    ns: dict = {"__name__": "__main__"}
    try:
        exec(compile(script, str(README), "exec"), ns)
        env, out, small = ns["env"], ns["out"], ns["small"]
        n = env.batch_size[0]
        small_obs = list(small.reset()["observation"].shape)
    finally:
        for name in ("env", "small"):
            if name in ns:
                ns[name].close()
    assert f"num_envs={n}" in code and f"batch_size [{n}]" in code  # what the comments say
    assert list(ns["td_obs_shape"]) == [n, 6, 15, 15] and f'td["observation"]: ({n}, 6, 15, 15)' in code
    for key in ("success", "collision"):
        assert out["next", key].dtype == torch.bool and list(out["next", key].shape) == [n, 1]
    assert f"# bool ({n}, 1)" in code
    assert list(small.batch_size) == [8] and small_obs == [8, 6, 15, 15]
    assert n <= 256, "keep the quick start quick"


def _slug(heading: str) -> str:
    """GitHub's anchor of a markdown heading."""
    text = re.sub(r"\[([^\]]*)\]\([^)]*\)", r"\1", heading.strip().lower())
    return re.sub(r"[^\w\- ]", "", text).replace(" ", "-")


def _anchors(path: Path) -> set[str]:
    seen: dict[str, int] = {}
    out = set()
    for heading in re.findall(r"^#+ (.+?)\s*$", _strip_code(path.read_text(), inline=False), re.M):
        s = _slug(heading)
        out.add(s if s not in seen else f"{s}-{seen[s]}")
        seen[s] = seen.get(s, 0) + 1
    return out


def _strip_code(text: str, inline: bool = True) -> str:
    text = re.sub(r"^```.*?^```", "", text, flags=re.M | re.S)
    return re.sub(r"`[^`\n]*`", "", text) if inline else text


def _links(path: Path) -> list[str]:
    return re.findall(r"\]\(([^)\s]+)(?:\s+\"[^\"]*\")?\)", _strip_code(path.read_text()))


@pytest.mark.parametrize("page", PAGES, ids=lambda p: str(p.relative_to(ROOT)))
def test_relative_links_resolve(page):
    links = _links(page)
    assert page != README or len(links) >= 10
    bad = []
    for link in links:
        if re.match(r"^[a-z][a-z0-9+.-]*:", link):  # http:, https:, mailto: ...
            continue
        target, _, anchor = link.partition("#")
        path = (page.parent / target).resolve() if target else page
        if not path.exists():
            bad.append(f"{link}: no file {path}")
        elif ROOT.resolve() not in path.parents and path != ROOT.resolve():
            bad.append(f"{link}: points outside the repository")
        elif anchor and path.suffix == ".md" and anchor not in _anchors(path):
            bad.append(f"{link}: no heading #{anchor} in {path.relative_to(ROOT)}")
    assert not bad, f"{page.relative_to(ROOT)}: " + "; ".join(bad)


#: A repository path in inline code: a top-level folder of the repository, then a path (no placeholders).
REPO_PATH = re.compile(r"`((?:benchmarks|conf|data|docs|hybridnav|models|results|tests)/[\w./-]*)`")


@pytest.mark.parametrize("page", PAGES, ids=lambda p: str(p.relative_to(ROOT)))
def test_repository_paths_in_the_text_exist(page):
    """Every repository path a page names in inline code exists in the repository (``hybridnav/_data/``
    is built by the wheel, ``hybridnav/GridNav-v0`` is the Gymnasium id)."""
    text = re.sub(r"^```.*?^```", "", page.read_text(), flags=re.M | re.S)
    paths = {
        p for p in REPO_PATH.findall(text) if not p.startswith(("hybridnav/_data", "hybridnav/GridNav-"))
    }
    missing = sorted(p for p in paths if not (ROOT / p).exists())
    assert not missing, f"{page.relative_to(ROOT)} names paths the repository does not have: {missing}"


def test_results_markers_are_where_the_report_can_rewrite_them():
    for page in (README, ROOT / "docs" / "results.md"):
        text = page.read_text()
        opened = re.findall(r"^<!-- results:(\w+) -->$", text, re.M)
        closed = re.findall(r"^<!-- /results:(\w+) -->$", text, re.M)
        assert opened and opened == closed, page
    marker = r"^<!-- results:(\w+) -->$"
    assert "dynamic50" in re.findall(marker, README.read_text(), re.M)
    assert "table1" in re.findall(marker, (ROOT / "docs" / "results.md").read_text(), re.M)
    assert len(README.read_text().splitlines()) <= 150, "the README is a front page"


def _ci_command(label: str) -> str:
    lines = (ROOT / ".ci" / "run").read_text().splitlines()
    i = lines.index(f"# {label} (README)")
    return lines[i + 1].strip()


def test_setup_and_test_commands_match_ci():
    text = README.read_text()
    setup = fenced(section(text, "Set-up"), "bash")
    tests = fenced(section(text, "Tests"), "bash")
    assert setup and setup[0].strip() == SETUP == _ci_command("Set-up")
    assert tests and tests[0].strip() == TEST == _ci_command("Tests")
    assert "download.pytorch.org/whl/cpu" in section(text, "Set-up")  # the CPU wheel note
