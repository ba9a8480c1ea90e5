"""The README's copy-paste snippets run as written: the first ```python block of each section below.

They run in this process (imports and compiled programs are shared with the other tests) from a
temporary directory, so whatever they write stays out of the checkout.
"""

import os
import re
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

import pytest  # noqa: E402

README = Path(__file__).resolve().parents[1] / "README.md"
SECTIONS = ("Use our tasks with your trainer", "Use CMC on your task")


def snippet(heading: str) -> str:
    """The first python code block between `## heading` and the next `## ` heading."""
    text = README.read_text()
    start = re.search(rf"^## {re.escape(heading)}[ \t]*$", text, re.M)
    assert start, f"README.md has no section '## {heading}'"
    rest = text[start.end() :]
    end = re.search(r"^## ", rest, re.M)
    section = rest[: end.start()] if end else rest
    block = re.search(r"^```python\n(.*?)^```", section, re.M | re.S)
    assert block, f"section '## {heading}' of README.md has no ```python block"
    return block.group(1)


@pytest.mark.parametrize("heading", SECTIONS)
def test_readme_snippet_runs(heading, tmp_path, monkeypatch):
    pytest.importorskip("brax")
    pytest.importorskip("mujoco_playground")
    pytest.importorskip("gymnasium")
    code = snippet(heading)
    monkeypatch.chdir(tmp_path)
    exec(compile(code, f"README.md ({heading})", "exec"), {"__name__": "__main__"})
