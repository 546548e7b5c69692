"""The Python example of docs/psr.md runs and prints what the page says it prints."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

DOC = Path(__file__).resolve().parents[1] / "docs" / "psr.md"


def test_the_psr_page_example_prints_what_it_promises(pomdp_dir: Path, capsys: pytest.CaptureFixture[str]) -> None:
    text = DOC.read_text()
    code = re.search(r"```python\n(.*?)```", text, re.S)
    promised = re.search(r"This prints `(.*?)`", text)
    assert code and promised, "docs/psr.md lost its example or the line saying what it prints"
    source = code.group(1).replace('"../shared/data/pomdp/', f'"{pomdp_dir.as_posix()}/')
    capsys.readouterr()  # drop what an earlier test's server thread may still print ("(viser) Server stopped")
    exec(compile(source, str(DOC), "exec"), {"__name__": "docs_psr_example"})
    printed = [line for line in capsys.readouterr().out.splitlines() if not line.startswith("(viser)")]
    assert "\n".join(printed).strip() == promised.group(1)
