"""The PIL wire layout and glue (no toolchain needed): field order from the struct model, raw bits,
the layout hash, and the stack-depth analysis of GCC call graphs."""

from __future__ import annotations

import struct
from pathlib import Path

import pytest

from busr.control.controller import initial_state
from busr.numeric.backends import make_backend
from busr.scenario.files import load_scenario
from busr.scenario.robot_params import robot_params
from busr.sim.sensors import make_inputs
from pil import glue
from pil.stack import CallGraph
from sil.layout import wire_layout


@pytest.mark.parametrize("numeric, width", [("f64", 8), ("f32", 4), ("fixed", 4)])
def test_parameters_and_inputs_travel_as_raw_bits_in_struct_order(numeric: str, width: int) -> None:
    cfg = load_scenario("straight")
    b = make_backend(numeric)
    lay = wire_layout(b, max_neighbours=2)
    p = robot_params(cfg, b, 0, "adrc", "limited")
    inp = make_inputs(b, [1.0, 2.0, 3.0], 0.5, [0.1, 0.2, 0.3], [0.0] * 3, [0.1] * 3, [[4.0, 5.0, 6.0]])
    raw = lay.params.pack(p)
    paths = [x.path for x in lay.params.scalars]
    assert paths[:3] == ["controller", "h", "vertex[0]"] and paths[-1] == "alloc.servo_step_max"
    assert "neighbour_vertex[1][1]" in paths and "n_neighbours" in paths
    fmt = {8: "<Q", 4: "<I"}[width]
    offset = 4  # after the int32 controller field
    assert struct.unpack_from(fmt, raw, offset)[0] == b.bits(p.h)
    n_at = sum(4 if not x.real else width for x in lay.params.scalars[: paths.index("n_neighbours")])
    assert struct.unpack_from("<I", raw, n_at)[0] == len(p.neighbour_weight) == 1
    bits = lay.inputs.unpack_bits(lay.inputs.pack(inp))
    # ... neighbour_pos[2][3], neighbour_age[2], neighbour_valid[2]: slot 1 unused (zero)
    assert bits[0] == b.bits(inp.pos[0]) and bits[-8] == b.bits(inp.neighbour_pos[0][2])
    assert bits[-4:] == (b.bits(inp.neighbour_age[0]), 0, 1, 0)
    assert lay.state.unpack_bits(lay.state.pack(initial_state(b))) == (0,) * len(lay.state.scalars)


def test_the_layout_hash_tells_builds_apart() -> None:
    f32, fx = make_backend("f32"), make_backend("fixed")
    assert wire_layout(f32, 1).digest() == wire_layout(f32, 1).digest()
    assert len({wire_layout(f32, 1).digest(), wire_layout(f32, 2).digest(), wire_layout(fx, 1).digest()}) == 3
    assert wire_layout(fx, 1).digest() != wire_layout(make_backend("f64"), 1).digest()


def test_glue_copies_every_field() -> None:
    b = make_backend("f64")
    lay = wire_layout(b, 3)
    files = glue.render(b, lay, max_robots=4)
    c = files["pil_glue.c"]
    for x in (*lay.params.scalars, *lay.inputs.scalars):
        assert f"->{x.path} = " in c
    for x in (*lay.outputs.scalars, *lay.state.scalars):
        assert f"->{x.path})" in c
    assert f"#define PIL_PARAMS_BYTES {lay.params.size}u" in files["pil_glue.h"]
    assert "rd64" in c and "busr_step(&params[robot]" in c


def test_stack_depth_follows_the_deepest_call_path(tmp_path: Path) -> None:
    ci = tmp_path / "a.ci"
    ci.write_text(
        'graph: { title: "a.c"\n'
        'node: { title: "main" label: "main\\na.c:1:5\\n16 bytes (static)" }\n'
        'node: { title: "a.c:leaf" label: "leaf\\na.c:2:5\\n40 bytes (static)" }\n'
        'node: { title: "mid" label: "mid\\na.c:3:5\\n8 bytes (dynamic,bounded)" }\n'
        'node: { title: "memcpy" label: "memcpy\\n<built-in>" shape : ellipse }\n'
        'edge: { sourcename: "main" targetname: "mid" label: "" }\n'
        'edge: { sourcename: "main" targetname: "memcpy" label: "" }\n'
        'edge: { sourcename: "mid" targetname: "a.c:leaf" label: "" }\n'
        "}\n"
    )
    depth, path, unknown = CallGraph.read([ci]).deepest("main")
    assert (depth, path, unknown) == (64, ["main", "mid", "leaf"], ["memcpy"])
    ci.write_text(
        ci.read_text().replace(
            '"a.c:leaf" label: ""',
            '"a.c:leaf" label: "" }\nedge: { sourcename: "a.c:leaf" targetname: "mid" label: ""',
        )
    )
    with pytest.raises(ValueError, match="recursion"):
        CallGraph.read([ci]).deepest("main")
