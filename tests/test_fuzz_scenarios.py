"""Property-based fuzz test (issue 15): ``nadare validate`` on mutated built-in scenarios
never ends in a traceback — it says "valid" (exit 0) or prints one ``error: ...`` line
(exit 2).

The mutations are those of scripts/fuzz_scenarios.py (types, numbers incl. 0, −1, nan,
inf, 1e300, tiny; strings, booleans, lists of the wrong shape, nested lists, deleted
and unknown keys, ``--set`` items, corrupted bytes; at random keys of every depth),
drawn by hypothesis with a fixed seed (derandomize) so that CI runs the same cases every
time. Every case runs with ``--set limits.max_particles=150000`` and terrain built-ins at
a coarser spacing, mostly without their variants, so that a mutation that stays valid
is quick to build (scripts/fuzz_scenarios.py runs a larger campaign).
"""

from __future__ import annotations

import importlib.util
import logging
import sys
import tempfile
from pathlib import Path

from hypothesis import HealthCheck, given, note, settings
from hypothesis import strategies as st

ROOT = Path(__file__).resolve().parents[1]
_spec = importlib.util.spec_from_file_location("fuzz_scenarios", ROOT / "scripts/fuzz_scenarios.py")
fuzz = importlib.util.module_from_spec(_spec)
sys.modules["fuzz_scenarios"] = fuzz  # dataclasses look their module up
_spec.loader.exec_module(fuzz)

#: Cases per CI run (about 25 s on 2 shared cores).
CASES = 500

DOCS = fuzz.bases()
NAMES = fuzz.weighted_names(sorted(DOCS), DOCS)
VALIDATE = fuzz.Validator()
FOLDER = tempfile.TemporaryDirectory(prefix="nadare-fuzz-")


@settings(
    derandomize=True,
    max_examples=CASES,
    deadline=None,
    database=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)
@given(data=st.data())
def test_validate_never_ends_in_a_traceback(data):
    logging.getLogger("nadare").setLevel(logging.ERROR)
    case = fuzz.make_case(lambda options: data.draw(st.sampled_from(list(options))), DOCS, NAMES)
    path = Path(FOLDER.name) / "case.toml"
    path.write_bytes(case.text)
    out = VALIDATE(path, case.sets)
    note(f"base {case.base}; mutations {case.mutations}")
    assert out.ok, (
        f"{out.signature}\nbase: {case.base}\nmutations: {case.mutations}\n"
        f"file:\n{case.text.decode(errors='replace')}\n{out.trace}"
    )
