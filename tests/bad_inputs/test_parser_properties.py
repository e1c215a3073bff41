"""Property-based tests of the file parsers (hypothesis).

Random valid campaigns round trip through write → read exactly (and the text is
a fixed point); any other bytes, text or JSON raise InputError and nothing else.
"""

from __future__ import annotations

import json
import tempfile
from contextlib import contextmanager
from functools import partial
from pathlib import Path
from random import Random

import numpy as np
import pytest
from hypothesis import HealthCheck, Phase, find, given, settings
from hypothesis import strategies as st

from calibration.campaigns.measurements import (
    BALLBAR_HEADER,
    MAX_LENGTH_MM,
    MIN_LENGTH_MM,
    POSITION_HEADER,
    BallbarMeasurements,
    PositionMeasurements,
    ballbar_csv_text,
    read_ballbar_csv,
    read_position_csv,
    write_ballbar_csv,
    write_position_csv,
)
from cpm_model.core.exceptions import InputError
from cpm_model.kinematics.params import PlaneParams, ReducedParams
from cpm_model.machines.builtin import STROKES_MM
from cpm_model.machines.param_files import load_params, params_from_dict, params_to_dict
from tests.helpers import BUILTIN

SETTINGS = settings(
    max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)

reading = st.tuples(
    *(st.floats(0.0, s, allow_nan=False, allow_subnormal=False) for s in STROKES_MM)
)
length = st.floats(MIN_LENGTH_MM, MAX_LENGTH_MM, allow_nan=False)
point = st.tuples(*(st.floats(-2000.0, 2000.0, allow_nan=False) for _ in range(3)))
small_error = st.tuples(*(st.floats(-0.5, 0.5, allow_nan=False) for _ in range(3)))


@contextmanager
def _scratch():
    """A fresh temporary folder per example (function-scoped fixtures are not reset)."""
    with tempfile.TemporaryDirectory(prefix="cpm_prop_") as tmp:
        yield Path(tmp)


@SETTINGS
@given(rows=st.lists(st.tuples(reading, length), min_size=1, max_size=30))
def test_ballbar_csv_round_trip_is_exact(rows):
    d = np.array([r[0] for r in rows])
    meas = BallbarMeasurements(d_mm=d, length_mm=[r[1] for r in rows])
    with _scratch() as tmp:
        path = write_ballbar_csv(meas, tmp / "bb.csv")
        back = read_ballbar_csv(path, machine=BUILTIN)
        np.testing.assert_array_equal(back.d_mm, meas.d_mm)
        np.testing.assert_array_equal(back.length_mm, meas.length_mm)
        assert ballbar_csv_text(back) == path.read_text()


@SETTINGS
@given(
    rows=st.lists(st.tuples(reading, small_error), min_size=1, max_size=30),
    origin=point,
)
def test_position_csv_round_trip_is_exact(rows, origin):
    """Measured positions p = d + origin + error (|error| ≤ 0.5 mm per axis): each
    coordinate spans its reading's span ± 1 mm, so the unit checks (metres: span < 1 %
    of the readings' span; micrometres: > 100x) never apply and the file must read back."""
    d = np.array([r[0] for r in rows])
    p = d + np.array(origin) + np.array([r[1] for r in rows])
    meas = PositionMeasurements(d_mm=d, p_mm=p)
    with _scratch() as tmp:
        path = write_position_csv(meas, tmp / "pos.csv")
        back = read_position_csv(path, machine=BUILTIN)
    np.testing.assert_array_equal(back.d_mm, meas.d_mm)
    np.testing.assert_array_equal(back.p_mm, meas.p_mm)


@SETTINGS
@given(
    rows=st.lists(st.tuples(reading, length), min_size=1, max_size=8),
    bom=st.booleans(),
    crlf=st.booleans(),
    pad=st.sampled_from(["", " ", "  "]),
    blank=st.booleans(),
)
def test_ballbar_csv_formatting_variants_read_the_same_numbers(rows, bom, crlf, pad, blank):
    lines = [",".join(f"{pad}{c}{pad}" for c in BALLBAR_HEADER)]
    for (d1, d2, d3), ell in rows:
        lines.append(",".join(f"{pad}{v!r}{pad}" for v in (d1, d2, d3, ell)))
        if blank:
            lines.append("")
    text = ("\r\n" if crlf else "\n").join(lines) + "\n"
    with _scratch() as tmp:
        path = tmp / "bb.csv"
        path.write_bytes((b"\xef\xbb\xbf" if bom else b"") + text.encode())
        back = read_ballbar_csv(path, machine=BUILTIN)
        np.testing.assert_array_equal(back.d_mm, [r[0] for r in rows])
        np.testing.assert_array_equal(back.length_mm, [r[1] for r in rows])


def _only_input_error(fn, path: Path) -> None:
    try:
        fn(path)
    except InputError as exc:
        message = str(exc)
        assert "\n" not in message and message.startswith(str(path)), message


cells = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True).map(repr),
    st.text(alphabet=st.characters(blacklist_categories=("Cs",)), max_size=6),
    st.sampled_from(["", "1e999", "-0", "0x1", "1_0", '"1"', "nan", "٣", "1,5"]),
)
csv_rows = st.lists(cells, max_size=7).map(",".join) | st.tuples(reading, length).map(
    lambda r: ",".join(repr(v) for v in (*r[0], r[1]))
)
"""Rows of random cells, or valid ball-bar rows (so some files parse)."""
csv_bodies = st.lists(csv_rows, max_size=6)


@settings(max_examples=150, deadline=None)
@given(
    header=st.sampled_from([",".join(BALLBAR_HEADER), ",".join(POSITION_HEADER), "", "x,y"]),
    body=csv_bodies,
    sep=st.sampled_from(["\n", "\r\n", "\r"]),
)
def test_garbage_csv_text_raises_only_input_error(header, body, sep):
    with _scratch() as tmp:
        path = tmp / "g.csv"
        path.write_text(sep.join([header, *body]), encoding="utf-8", errors="surrogatepass")
        for reader in (
            partial(read_ballbar_csv, machine=BUILTIN),
            partial(read_position_csv, machine=BUILTIN),
        ):
            _only_input_error(reader, path)


@settings(max_examples=150, deadline=None)
@given(data=st.binary(max_size=200))
def test_garbage_bytes_raise_only_input_error(data):
    with _scratch() as tmp:
        path = tmp / "g.bin"
        path.write_bytes(data)
        for reader in (
            partial(read_ballbar_csv, machine=BUILTIN),
            partial(read_position_csv, machine=BUILTIN),
            partial(load_params, machine=BUILTIN),
        ):
            _only_input_error(reader, path)


json_values = st.recursive(
    st.none()
    | st.booleans()
    | st.integers(-(10**400), 10**400)
    | st.floats(allow_nan=False, allow_infinity=False)
    | st.text(max_size=8),
    lambda children: (
        st.lists(children, max_size=4)
        | st.dictionaries(
            st.sampled_from(
                ["model", "gamma_deg", "theta_deg", "dq_mm", "dl_mm", "d0_mm", "limbs", "u"]
                + ["n_mm", "report", "x"]
            ),
            children,
            max_size=6,
        )
    ),
    max_leaves=20,
)


def _near_axis_limb(axis: int):
    """A plane limb whose normal is within ~0.1 rad of base axis `axis`, scaled to
    unit length or left slightly off it (then the object is invalid)."""
    tilt = st.tuples(*(st.floats(-0.1, 0.1) for _ in range(3)))
    unit = st.booleans()

    def build(t, scaled, gamma_deg, n_mm):
        u = np.eye(3)[axis] + np.array(t)
        u = u / np.linalg.norm(u) if scaled else u
        return {"u": [float(x) for x in u], "gamma_deg": gamma_deg, "n_mm": n_mm}

    return st.builds(build, tilt, unit, st.floats(-10, 10) | json_values, st.floats(-10, 10))


three_angles = st.lists(st.floats(-5.0, 5.0), min_size=3, max_size=3)
angle_lists = three_angles | st.lists(st.floats(-5.0, 5.0), min_size=2, max_size=4)
"""Small numbers, mostly three of them (valid), or two or four."""
near_valid_limbs = st.tuples(*(_near_axis_limb(i) for i in range(3))).map(list)
mixed_models = st.fixed_dictionaries(
    {"model": st.sampled_from(["reduced", "plane"])},
    optional={
        "gamma_deg": json_values,
        "theta_deg": st.lists(st.floats(-90, 90), max_size=4) | json_values,
        "dq_mm": json_values,
        "dl_mm": json_values,
        "d0_mm": json_values,
        "limbs": st.lists(
            st.fixed_dictionaries(
                {}, optional={"u": json_values, "gamma_deg": json_values, "n_mm": json_values}
            ),
            max_size=4,
        ),
    },
)
"""Either model with any mix of both models' keys: mostly wrong keys or values."""
reduced_models = st.fixed_dictionaries(
    {
        "model": st.just("reduced"),
        "gamma_deg": angle_lists | json_values,
        "theta_deg": angle_lists | st.lists(st.floats(-90, 90), max_size=4),
    },
    optional={"dq_mm": angle_lists, "dl_mm": st.floats(-1.0, 1.0) | json_values},
)
"""Reduced-model objects with the right keys and near-valid values."""
plane_models = st.fixed_dictionaries(
    {"model": st.just("plane"), "limbs": near_valid_limbs},
    optional={"d0_mm": angle_lists | json_values},
)
"""Plane-model objects with the right keys and near-valid limbs."""
models = st.one_of(mixed_models, reduced_models, plane_models)


@pytest.mark.slow
@settings(max_examples=300, deadline=None)
@given(obj=st.one_of(json_values, models))
def test_random_parameter_objects_raise_only_input_error(obj):
    """Anything else is refused with one line; what is accepted saves and reloads as itself."""
    try:
        params = params_from_dict(obj, source="random.json", machine=BUILTIN)
    except InputError as exc:
        assert str(exc).startswith("random.json") and "\n" not in str(exc)
    else:
        saved = params_to_dict(params)
        assert (
            params_to_dict(params_from_dict(json.loads(json.dumps(saved)), machine=BUILTIN))
            == saved
        )


@settings(max_examples=100, deadline=None)
@given(text=st.text(max_size=80) | st.from_regex(r"\{.*\}", fullmatch=True))
def test_random_json_text_raises_only_input_error(text):
    with _scratch() as tmp:
        path = tmp / "g.json"
        path.write_text(text, encoding="utf-8", errors="surrogatepass")
        _only_input_error(partial(load_params, machine=BUILTIN), path)


def _accepted(reader, text: str) -> bool:
    with _scratch() as tmp:
        path = tmp / "f"
        path.write_text(text, encoding="utf-8", errors="surrogatepass")
        try:
            reader(path)
        except InputError:
            return False
    return True


def read_ballbar_csv_text(header: str, rows):
    with _scratch() as tmp:
        path = tmp / "f.csv"
        path.write_text("\n".join([header, *rows]), encoding="utf-8")
        return read_ballbar_csv(path, machine=BUILTIN)


def _loads(obj) -> bool:
    try:
        params_from_dict(obj, source="random.json", machine=BUILTIN)
    except InputError:
        return False
    return True


FIND = settings(max_examples=500, database=None, phases=[Phase.generate])  # no shrinking


def test_the_garbage_strategies_also_reach_valid_inputs():
    """The "only InputError" properties above are not vacuous: the same strategies also
    produce inputs that parse (hypothesis.find searches them for one of each kind)."""
    for kind, cls in (("reduced", ReducedParams), ("plane", PlaneParams)):
        obj = find(
            models,
            lambda o, k=kind: o["model"] == k and _loads(o),
            settings=FIND,
            random=Random(0),
        )
        assert isinstance(params_from_dict(obj, machine=BUILTIN), cls)
    header = ",".join(BALLBAR_HEADER)
    rows = find(
        csv_bodies,
        lambda b: _accepted(partial(read_ballbar_csv, machine=BUILTIN), "\n".join([header, *b])),
        settings=FIND,
        random=Random(0),
    )
    assert len(read_ballbar_csv_text(header, rows).length_mm) == len(rows) >= 1
