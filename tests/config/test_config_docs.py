"""docs/config.md lists every settable key of the models, and no key that is gone."""

from __future__ import annotations

import re
from pathlib import Path

from ravencam.config.loader import describe_keys, env_name

DOC = Path(__file__).resolve().parents[2] / "docs" / "config.md"


def table_rows() -> dict[str, str]:
    text = DOC.read_text(encoding="utf-8")
    begin, end = text.index("<!-- keys:begin -->"), text.index("<!-- keys:end -->")
    rows = re.findall(r"^\| `([^`]+)` \| (.*)$", text[begin:end], flags=re.MULTILINE)
    return dict(rows)


def test_docs_list_every_key_with_its_environment_variable():
    rows = table_rows()
    keys = [info.key for info in describe_keys()]
    missing = [k for k in keys if k not in rows]
    stale = [k for k in rows if k not in keys]
    hint = "regenerate the table with `ravencam config keys --markdown`"
    assert not missing, f"docs/config.md lacks {missing}; {hint}"
    assert not stale, f"docs/config.md lists keys that are gone: {stale}; {hint}"
    for key in keys:
        assert rows[key].startswith(f"`{env_name(key)}` |"), key
