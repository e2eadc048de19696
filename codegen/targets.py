"""Targets of the generator: which numeric backends each supports and how it is compiled."""

from __future__ import annotations

from dataclasses import dataclass

from busr.errors import ConfigError
from busr.numeric.backends import Backend, make_backend

COMMON_FLAGS = ("-std=c99", "-O2", "-ffp-contract=off", "-fno-math-errno")
"""Numeric contract of every build (DESIGN.md): no FMA contraction, no fast-math."""

WARNING_FLAGS = ("-Wall", "-Wextra", "-Werror", "-Wdouble-promotion")

STRICT_WARNING_FLAGS = ("-Wconversion", "-Wsign-conversion", "-Wshadow", "-Wstrict-prototypes", "-pedantic")
"""On top of WARNING_FLAGS for the generated protocol C (integer-only code: every conversion explicit)."""


@dataclass(frozen=True)
class Target:
    name: str
    description: str
    numerics: tuple[str, ...]  # backend kinds accepted: "f64", "f32", "fixed"
    compiler: str
    arch_flags: tuple[str, ...]
    apt_packages: tuple[str, ...]
    predicts_branches: bool = True
    """An out-of-order core with a branch predictor (x86, Cortex-A): a data-dependent branch
    mispredicts half the time, so kernels take masks instead; the in-order Cortex-M4 pays no
    misprediction and runs the fewer instructions of a branch."""

    @property
    def flags(self) -> tuple[str, ...]:
        """Compile flags: architecture, numeric contract, warnings."""
        return (*self.arch_flags, *COMMON_FLAGS, *WARNING_FLAGS)

    @property
    def protocol_flags(self) -> tuple[str, ...]:
        """Compile flags of the generated protocol C: ``flags`` plus the strict warnings."""
        return (*self.flags, *STRICT_WARNING_FLAGS)


TARGETS: dict[str, Target] = {
    "host": Target(
        "host",
        "the build machine, for SIL through cffi",
        ("f64", "f32", "fixed"),
        "gcc",
        (),
        ("gcc",),
    ),
    "jetson": Target(
        "jetson",
        "NVIDIA Jetson TK1, 32-bit ARMv7 Cortex-A15, hard float",
        ("f64", "f32"),
        "arm-linux-gnueabihf-gcc",
        ("-mcpu=cortex-a15", "-mfpu=neon-vfpv4", "-mfloat-abi=hard"),
        ("gcc-arm-linux-gnueabihf", "libc6-dev-armhf-cross"),
    ),
    "jetson-aarch64": Target(
        "jetson-aarch64",
        "NVIDIA Jetson Nano / TX2 / Xavier / Orin, 64-bit ARMv8, Cortex-A57 to A78AE",
        ("f64", "f32"),
        "aarch64-linux-gnu-gcc",
        ("-mcpu=cortex-a57",),
        ("gcc-aarch64-linux-gnu", "libc6-dev-arm64-cross"),
    ),
    "stm32f407": Target(
        "stm32f407",
        "STM32F407 MCU, Cortex-M4F with single-precision FPv4-SP",
        ("f32", "fixed"),
        "arm-none-eabi-gcc",
        ("-mcpu=cortex-m4", "-mthumb", "-mfpu=fpv4-sp-d16", "-mfloat-abi=hard"),
        ("gcc-arm-none-eabi", "libnewlib-arm-none-eabi"),
        predicts_branches=False,
    ),
}

PAIRS: tuple[tuple[str, str], ...] = (
    ("host", "f64"),
    ("host", "f32"),
    ("host", "fixed"),
    ("jetson", "f64"),
    ("jetson", "f32"),
    ("jetson-aarch64", "f64"),
    ("jetson-aarch64", "f32"),
    ("stm32f407", "f32"),
    ("stm32f407", "fixed"),
)
"""The (target, numeric) pairs with golden copies; ``fixed`` is the default Q format."""


def backend_kind(b: Backend) -> str:
    return "fixed" if b.kind == "fixed" else b.name


def resolve(target: str, numeric: str) -> tuple[Target, Backend]:
    """The target and backend of a (target, numeric) pair, or a ConfigError naming the field."""
    t = TARGETS.get(target)
    if t is None:
        raise ConfigError(f"target: unknown target {target!r} (one of {', '.join(TARGETS)})")
    try:
        b = make_backend(numeric)
    except ValueError as e:
        raise ConfigError(f"numeric: {e}") from None
    check_supported(t, b, numeric)
    return t, b


def check_supported(t: Target, b: Backend, numeric: str | None = None) -> None:
    """A ConfigError unless ``t`` supports backend ``b`` (``numeric``: its name as given)."""
    if backend_kind(b) not in t.numerics:
        raise ConfigError(
            f"numeric: {t.name} supports {', '.join(n if n != 'fixed' else 'fixed/qF' for n in t.numerics)}, "
            f"not {numeric or b.name}"
        )
