"""README.md and the docs/ pages render as meant: every code fence closed and no text on a fence line
(checked by a CommonMark fence scanner and against markdown-it-py's parse); every Python block of the
README and of docs/usage.md runs as written (in a directory holding a small run named as there)."""

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
RUNNABLE = ["README.md", "docs/usage.md"]  # the pages whose Python blocks are run
BLOCKS = [(name, block) for name in RUNNABLE
          for block in re.findall(r"```python\n(.*?)```", (ROOT / name).read_text(), flags=re.S)]
DOCUMENTS = ["README.md", "CHANGELOG.md", *sorted(p.relative_to(ROOT).as_posix() for p in (ROOT / "docs").glob("*.md"))]
FENCE = re.compile(r"^ {0,3}(`{3,}|~{3,})(.*)$")


def fence_problems(text: str) -> tuple[list[tuple[int, int]], list[str]]:
    """The fenced code blocks of ``text`` as (opening line, closing line), 1-based, and what is wrong:
    a fence never closed, or a line inside a block that looks like a closing fence with text after
    it (CommonMark: a closing fence holds nothing but the fence, so such a line does not close the
    block and the prose after it renders as code)."""
    blocks, problems = [], []
    lines = text.splitlines()
    i = 0
    while i < len(lines):
        match = FENCE.match(lines[i])
        if not match or (match.group(1)[0] == "`" and "`" in match.group(2)):
            i += 1
            continue
        fence, start = match.group(1), i
        i += 1
        while i < len(lines):
            inner = FENCE.match(lines[i])
            if inner and inner.group(1)[0] == fence[0] and len(inner.group(1)) >= len(fence):
                if not inner.group(2).strip():
                    break
                problems.append(f"line {i + 1}: text after a fence ({lines[i].strip()[:50]!r}): it does not "
                                "close the block, so it and what follows render as code")
            i += 1
        if i >= len(lines):
            problems.append(f"line {start + 1}: the fence {lines[start].strip()!r} is never closed")
        blocks.append((start + 1, i + 1))
        i += 1
    return blocks, problems


def test_the_fence_checker_catches_an_unclosed_fence_and_text_on_a_fence_line():
    assert fence_problems("a\n\n```bash\nx\n```\n\ntext\n") == ([(3, 5)], [])
    assert fence_problems("```bash\nx\n``` Swapping the approximator\n\n```python\ny\n```\n")[1][0].startswith(
        "line 3: text after a fence")
    assert "never closed" in fence_problems("```bash\nx\n")[1][0]
    assert fence_problems("~~~\n```\n~~~\n") == ([(1, 3)], [])


@pytest.mark.parametrize("name", DOCUMENTS)
def test_every_code_fence_is_closed_and_holds_no_prose(name):
    blocks, problems = fence_problems((ROOT / name).read_text())
    assert not problems, problems


@pytest.mark.parametrize("name", DOCUMENTS)
def test_markdown_it_sees_the_same_code_blocks(name):
    markdown_it = pytest.importorskip("markdown_it")
    text = (ROOT / name).read_text()
    tokens = markdown_it.MarkdownIt("commonmark").parse(text)
    fences = [(t.map[0] + 1, t.map[1]) for t in tokens if t.type == "fence"]
    assert fences == fence_problems(text)[0]
    lines = text.splitlines()
    for start, end in fences:  # each block ends on a bare closing fence
        assert end > start and FENCE.match(lines[end - 1]) and not FENCE.match(lines[end - 1]).group(2).strip(), \
            (name, start)


def test_the_documents_have_python_blocks_and_the_readme_links_them():
    assert len(BLOCKS) >= 3
    readme = (ROOT / "README.md").read_text()
    links = re.findall(r"\]\((docs/[^)#]+\.md)", readme)
    assert {"docs/usage.md", "docs/trust.md", "docs/studies.md", "docs/ray_cluster.md"} <= set(links)
    assert all((ROOT / link).is_file() for link in links), links
    assert len(readme.splitlines()) <= 120  # a front page; the rest lives in docs/


@pytest.fixture(scope="module")
def readme_dir(tmp_path_factory):
    """A working directory with ``runs/quickstart``: a tiny Manutec r3 run (two trajectories)."""
    from approximators import ExactGP
    from torchtraj import experiment
    from torchtraj.learning import HermiteSimpson
    from torchtraj.strategies import HaltonStrategy
    from torchtraj.systems import ManutecR3

    root = tmp_path_factory.mktemp("readme")
    experiment.fit(ManutecR3(), ExactGP(max_iter=20, warm_max_iter=10), [HaltonStrategy()],
                   root / "runs" / "quickstart", solver=HermiteSimpson(intervals=20), budget=2,
                   handover=ROOT / "configs" / "handover" / "manutec_r3_paper.yaml", progress=False, logger="none")
    return root


@pytest.mark.parametrize("index", range(len(BLOCKS)), ids=[f"{name}-{i}" for i, (name, _) in enumerate(BLOCKS)])
def test_python_block_runs_as_written(index, readme_dir, monkeypatch, capsys):
    monkeypatch.chdir(readme_dir)
    namespace: dict = {}
    name, block = BLOCKS[index]
    exec(compile(block, f"{name} python block {index}", "exec"), namespace)  # noqa: S102
    if "closed_loop" in namespace:  # the policy block: a simulation Policy with the hand-over
        from torchtraj.simulation import SwitchedPolicy

        assert isinstance(namespace["closed_loop"], SwitchedPolicy)
    if "xdot" in namespace:
        assert tuple(namespace["xdot"].shape) == (10, 6)
