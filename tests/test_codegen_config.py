"""``busr codegen --config FILE --robot N|all``: each robot's parameters as ``const busr_params``,
bit for bit the values ``busr.scenario.robot_params.robot_params`` gives the reference."""

from __future__ import annotations

import numpy as np
import pytest

from busr.errors import ConfigError
from busr.numeric.backends import make_backend
from busr.scenario.files import scenario_path
from busr.scenario.parse import load_config
from busr.scenario.robot_params import robot_params
from codegen.generator import generate
from codegen.targets import TARGETS
from sil.cmodule import cached_module
from sil.layout import Layout, pack

pytestmark = pytest.mark.usefixtures("host_compiler")


@pytest.mark.parametrize("numeric", ["f64", "f32", "fixed", "q12"])
@pytest.mark.parametrize(("scenario", "actuators"), [("straight", "limited"), ("rectangle", "ideal")])
def test_config_literals_are_the_reference_bits(numeric: str, scenario: str, actuators: str) -> None:
    path = scenario_path(scenario)
    cfg = load_config(path)
    code = generate("host", numeric, path, robots="all", controller="pid", actuators=actuators)
    names = [f"busr_config_robot{i + 1}" for i in range(cfg.n)]
    cdef = code.files["busr.cdef"] + "".join(f"extern const busr_params {n};\n" for n in names)
    _, _, module = cached_module(
        f"_busr_cfg_{numeric}",
        code.all_files(),
        code.sources,
        cdef,
        code.preamble + '#include "busr_config.h"\n',
        TARGETS["host"].flags,
        "test-config",
    )
    ffi, lib = module.ffi, module.lib
    lay = Layout(ffi, cfg.max_neighbours)
    b = make_backend(numeric)
    for i, name in enumerate(names):
        c_bytes = bytes(ffi.buffer(ffi.new("busr_params *", getattr(lib, name))))
        c_bits = np.frombuffer(c_bytes, dtype=lay.dtype("busr_params", bits=True))
        ref = lay.array("busr_params", 1)
        pack(ref, 0, robot_params(cfg, b, i, "pid", actuators))
        assert lay.bits_view("busr_params", ref).tobytes() == c_bits.tobytes(), f"robot {i + 1}"


def test_one_robot_and_bad_robot_numbers() -> None:
    path = scenario_path("straight")
    one = generate("stm32f407", "f32", path, robots="2")
    assert "busr_config_robot2 = {" in one.files["busr_config.c"]
    assert "busr_config_robot1" not in one.files["busr_config.c"]
    assert ".limited = 1," in one.files["busr_config.c"]  # firmware targets run limited by default
    assert "f32 build" not in one.files["busr_config.h"]
    for bad in ("0", "4", "two"):
        with pytest.raises(ConfigError, match="robot"):
            generate("stm32f407", "f32", path, robots=bad)
    with pytest.raises(ConfigError, match="needs --config"):
        generate("stm32f407", "f32", robots="1")
