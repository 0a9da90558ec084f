"""Helpers of the tests that read a command's ``--json`` document from click's CliRunner.

Older click (< 8.2) mixes stderr (log lines, warnings) into ``result.stdout``; newer click keeps
them apart.  :func:`json_of` finds the document either way.
"""

import json


def json_of(result):
    """The last JSON object or array that starts a line of ``result.stdout`` (log lines around it ignored)."""
    text = result.stdout
    dec = json.JSONDecoder()
    found = None
    pos = 0
    for line in text.splitlines(keepends=True):
        if line[:1] in "{[":
            try:
                found, _ = dec.raw_decode(text, pos)
            except json.JSONDecodeError:
                pass
        pos += len(line)
    if found is None:
        raise AssertionError(f"no JSON document in the command's output:\n{text[-2000:]}")
    return found
