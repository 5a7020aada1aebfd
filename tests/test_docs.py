"""The project's documentation is complete and current (docs/, README.md).

- docs/protocol.md is what ``protocol.docgen`` renders from tfr.xml and tfr.dbc today, and it
  names every TFR message, enum entry, CAN frame and signal of those sources;
- every relative Markdown link in README.md and docs/*.md resolves to a file of the clone.
"""

from __future__ import annotations

import re
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

from protocol import docgen

ROOT = Path(__file__).resolve().parents[1]


def test_protocol_reference_is_current():
    assert docgen.DOC_PATH.read_text() == docgen.render(), \
        "docs/protocol.md is stale: run `python -m protocol.docgen` and commit it"


def test_protocol_reference_names_every_message_and_frame():
    import cantools

    text = docgen.render()
    root = ET.parse(docgen.XML_PATH).getroot()
    names = [m.get("name") for m in root.iter("message")] + [e.get("name") for e in root.iter("entry")]
    db = cantools.database.load_file(str(docgen.DBC_PATH))
    names += [m.name for m in db.messages] + [f"`{s.name}`" for m in db.messages for s in m.signals]
    assert names and len(root.findall(".//message")) > 0 and len(db.messages) > 0
    missing = [n for n in names if n not in text]
    assert not missing, f"protocol reference misses {missing}"


def test_docgen_check_flags_a_stale_file(tmp_path, monkeypatch):
    stale = tmp_path / "protocol.md"
    stale.write_text("# old\n")
    monkeypatch.setattr(docgen, "DOC_PATH", stale)
    assert docgen.main(["--check"]) == 1
    assert docgen.main([]) == 0 and docgen.main(["--check"]) == 0


def _markdown_files():
    return [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]


@pytest.mark.parametrize("md", _markdown_files(), ids=lambda p: str(p.relative_to(ROOT)))
def test_relative_links_resolve(md):
    broken = []
    for target in re.findall(r"\]\(([^)#\s]+)(?:#[^)]*)?\)", md.read_text()):
        if re.match(r"^[a-z]+:", target):     # http:, mailto: ...
            continue
        if not (md.parent / target).exists():
            broken.append(target)
    assert not broken, f"{md.name}: broken links {broken}"
