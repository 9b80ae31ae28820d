"""The C code's lists of the DBC's frames (the node's "known frame" test, the fuzz harness's)
hold exactly the DBC's frames, so a frame added to the DBC cannot be counted as unknown."""

from __future__ import annotations

import re

import pytest

from slipsense.binaries import source_root
from slipsense.host import protocol

REPO = source_root()


def _dbc_names() -> set[str]:
    return {m.name for m in protocol.database().messages}


def _ids_in(text: str) -> set[str]:
    return set(re.findall(r"SLIPSENSE_([A-Z0-9_]+)_FRAME_ID", text))


@pytest.mark.parametrize(("path", "start", "end"), [
    ("firmware/core/src/ss_app.c", "static bool in_dbc(uint32_t id)", "\n}\n"),
    ("firmware/fuzz/fuzz_can_rx.c", "static const uint32_t k_dbc_ids[] = {", "};"),
])
def test_the_c_list_of_dbc_frames_is_the_dbc(path, start, end):
    text = (REPO / path).read_text()
    block = text[text.index(start):]
    block = block[: block.index(end)]
    assert _ids_in(block) == _dbc_names()
