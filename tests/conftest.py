"""Shared test options and fixtures."""

from __future__ import annotations

import os
import random
import resource
import shutil
from collections.abc import Callable

import pytest
from hypothesis import settings

SEED_ENV = "BUSR_HYPOTHESIS_SEED"
"""Unset: every property test draws the same cases each run (hypothesis' derandomized mode, a
fixed seed per test).  An integer: that seed for every test.  ``random``: a seed drawn for the
run, shown in the header and with a failure.  No example database in any mode, so a verdict never
depends on what earlier runs on this machine found."""

settings.register_profile("busr-fixed", derandomize=True, database=None, print_blob=True)
settings.register_profile("busr-seeded", derandomize=False, database=None, print_blob=True)
settings.load_profile("busr-fixed" if os.environ.get(SEED_ENV, "") == "" else "busr-seeded")


def pytest_addoption(parser: pytest.Parser) -> None:
    parser.addoption(
        "--update-golden",
        action="store_true",
        default=False,
        help="rewrite the golden copies of the generated C (tests/golden) instead of comparing",
    )
    parser.addoption(
        "--durations-cpu",
        type=int,
        default=None,
        metavar="N",
        help="show the N tests with the most CPU seconds (this process and its subprocesses; 0: all)",
    )


@pytest.hookimpl(tryfirst=True)
def pytest_configure(config: pytest.Config) -> None:
    """``$BUSR_HYPOTHESIS_SEED`` becomes hypothesis' ``--hypothesis-seed`` (``random``: one drawn
    now, shown in the header and with any failure)."""
    seed = os.environ.get(SEED_ENV, "")
    if seed == "" or config.getoption("hypothesis_seed", None) is not None:
        return
    if seed == "random":
        seed = str(random.SystemRandom().getrandbits(32))
    elif not seed.isdigit():
        raise pytest.UsageError(f"{SEED_ENV}: an integer or 'random', got {seed!r}")
    config.option.hypothesis_seed = seed


SLOW_MODULES = {
    # QEMU boots, cross builds, CMake projects, libFuzzer, full 60 s scenarios per fixture
    "test_pil_runs.py",
    "test_pil_elf.py",
    "test_firmware_build.py",
    "test_firmware_export.py",
    "test_firmware_jetson_auth.py",
    "test_firmware_node.py",
    "test_firmware_onboard.py",
    "test_firmware_serial.py",
    "test_protocol_fuzz.py",
    "test_codegen_portability.py",
    "test_plot.py",
    "test_reference_scenarios.py",
    "test_fuzz_oracle.py",
    "test_firmware_nonce.py",
    "test_readme_firmware.py",
}
SLOW_TESTS = {
    # a test (every case of it) or one case (``name[id]``); 5 s or more of CPU each, measured with
    # --durations-cpu (full scenarios, real streams, clusters, whole SIL runs, PIL runs)
    "test_comms.py::test_comms_with_its_defaults_is_bit_identical_to_ideal_links",
    "test_comms.py::test_the_naive_method_lags_by_the_delay_and_the_compensated_one_holds_the_formation",
    "test_comms.py::test_bursty_loss_with_half_a_second_latency",
    "test_comms.py::test_robot_3_deaf_for_10_s_recovers_within_10_s",
    "test_comms.py::test_the_sweep_writes_its_json_and_figures_into_a_new_folder",
    "test_cli_sim.py::test_json_has_the_documented_fields",
    "test_cli_sim.py::test_straight_beats_table3",
    "test_cli_sim.py::test_report_prints_tables",
    "test_cli_sim.py::test_limited_mode_reports_saturation",
    "test_cli_sim.py::test_plot_writes_every_figure_as_png_and_pdf",
    "test_protocol_bus_auth.py::test_authenticated_stream_applies_every_pair_and_tracks_as_the_plain_one",
    "test_bus_serial.py::test_stream_straight_over_serial_every_pair_accepted_and_the_watchdog_expires_after",
    "test_campaign.py::test_a_wrong_build_fails_the_campaign_with_a_replayable_and_shrunk_scenario",
    "test_campaign.py::test_a_small_campaign_on_a_two_worker_local_cluster",
    "test_cli_sim.py::test_too_narrow_fixed_format_names_the_fix",
    "test_codegen_from_reference.py::test_a_changed_block_changes_the_c_and_sil_stays_exact",
    "test_codegen_from_reference.py::test_the_servo_rate_limit_bounds_every_step",
    "test_codegen_from_reference.py::test_the_servo_rate_limit_is_bit_exact_in_sil",
    "test_comms.py::test_batched_runs_give_the_bits_of_single_runs",
    "test_comms.py::test_delay_margins",
    "test_comms_sil.py::test_busr_sil_config_with_comms",
    "test_comms_sil.py::test_delay_loss_and_switching_are_bit_exact",
    "test_junit.py::test_pil_writes_its_run_as_a_case",
    "test_properties.py::test_desired_velocity",
    "test_properties.py::test_step",
    "test_protocol_bus.py::test_stream_straight_through_the_bus_rejects_nothing_and_tracks_like_the_simulation",
    "test_sil.py::test_a_whole_scenario_is_bit_exact",
    # 3 s or more of CPU each in one of two runs on a loaded 2-core machine (Frama-C proofs, cross
    # builds, QEMU boots, long seeded and property runs, SIL builds): a margin under the 4 s rule
    # (README), as a loaded machine's CPU seconds vary by a fifth
    "test_prove.py::test_fixed_point_every_robot_proven",
    "test_prove.py::test_a_broken_op_fails_the_proof_naming_its_line",
    "test_prove.py::test_protocol_every_frame_proven",
    "test_prove.py::test_float_build_residue_is_the_documented_one",
    "test_firmware_key_files.py::test_every_file_holding_the_key_is_0600_and_no_key_copy_stays",
    "test_firmware_key_files.py::test_without_key_the_new_key_file_lies_beside_the_build_folder",
    "test_firmware_key_files.py::test_a_jetson_build_with_a_key_writes_its_program_owner_only",
    "test_firmware_run.py::test_the_node_runs_on_qemu_takes_a_pair_and_stops_on_ctrl_c",
    "test_junit.py::test_pil_environment_problem_is_an_error_case",
    "test_protocol_auth.py::test_c_and_python_agree_on_over_100k_seeded_calls_with_candidates_and_injections",
    "test_protocol_receiver.py::test_c_receiver_decisions_equal_python_on_random_sequences",
    "test_protocol_bus_auth.py::test_the_delay_attack_on_the_bus_changes_nothing_in_the_closed_loop",
    "test_cli_properties.py::test_found_input_with_an_answer[sweep-latency-1e300]",
    "test_cli_properties.py::test_bad_codegen",
    "test_properties.py::test_allocation_blocks[f32]",
    "test_properties.py::test_binary_ops[q28]",
    "test_properties.py::test_allocation_blocks[f64]",
    "test_properties.py::test_adrc_blocks[f32]",
    "test_protocol_codec.py::test_c_encoder_bytes_equal_python_encoder_bytes[STATUS]",
    "test_comms_sil.py::test_the_robot_by_robot_path_sees_the_same_messages",
    "test_cli_properties.py::test_bad_sim",
    "test_sil.py::test_every_mode_is_bit_exact_over_the_transient[straight-fixed]",
    "test_sil.py::test_builds_are_cached_by_content",
}


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    """``slow`` on the tests above (``-m "not slow"``: the quick tier, README)."""
    for item in items:
        path, _, rest = item.nodeid.partition("::")
        module = path.split("/")[-1]
        case = f"{module}::{rest}"  # a case id may hold "/" (a file name)
        name = case.split("[")[0]
        if module in SLOW_MODULES or name in SLOW_TESTS or case in SLOW_TESTS:
            item.add_marker(pytest.mark.slow)


def pytest_report_header(config: pytest.Config) -> str:
    return _hypothesis_mode(config)


def _hypothesis_mode(config: pytest.Config) -> str:
    seed = config.getoption("hypothesis_seed", None)
    if seed is not None:
        return f"hypothesis: seed {seed} for every property test (replay: {SEED_ENV}={seed})"
    return f"hypothesis: derandomized, the same cases every run ({SEED_ENV}=N or =random to vary)"


@pytest.fixture
def update_golden(request: pytest.FixtureRequest) -> bool:
    return bool(request.config.getoption("--update-golden"))


def in_ci() -> bool:
    return os.environ.get("CI", "").lower() in ("1", "true", "yes")


@pytest.fixture(scope="session")
def require_tool() -> Callable[[str, str], str]:
    """``require_tool(command, apt_packages)``: the command's path; a missing tool fails the
    test under CI=true and skips it (naming the packages to install) elsewhere."""

    def require(command: str, packages: str) -> str:
        path = shutil.which(command)
        if path is None:
            msg = f"{command} not found: apt-get install {packages}"
            if in_ci():
                pytest.fail(msg)
            pytest.skip(msg)
        return path

    return require


@pytest.fixture(scope="session")
def host_compiler(require_tool: Callable[[str, str], str]) -> str:
    """The host C compiler the SIL builds use."""
    return require_tool(os.environ.get("CC", "gcc").split()[0], "gcc libc6-dev")


def _cpu_seconds() -> float:
    """User + system CPU seconds of this process and of its reaped children."""
    own = resource.getrusage(resource.RUSAGE_SELF)
    kids = resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + kids.ru_utime + kids.ru_stime


_CPU_TIMES: dict[str, float] = {}  # nodeid: CPU seconds of setup, call and teardown
_PHASE_START = pytest.StashKey[float]()


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item: pytest.Item, call: pytest.CallInfo):  # noqa: ARG001
    """Each phase's report carries its CPU seconds (``cpu_s``; xdist sends it to the controller)."""
    outcome = yield
    now = _cpu_seconds()
    outcome.get_result().cpu_s = now - item.stash.get(_PHASE_START, now)
    item.stash[_PHASE_START] = now


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_protocol(item: pytest.Item, nextitem: pytest.Item | None):  # noqa: ARG001
    item.stash[_PHASE_START] = _cpu_seconds()
    yield


def pytest_runtest_logreport(report: pytest.TestReport) -> None:
    cpu = getattr(report, "cpu_s", None)
    if cpu is not None:
        _CPU_TIMES[report.nodeid] = _CPU_TIMES.get(report.nodeid, 0.0) + cpu


def pytest_terminal_summary(terminalreporter, config: pytest.Config) -> None:  # noqa: ANN001
    if terminalreporter.stats.get("failed"):
        terminalreporter.write_line(_hypothesis_mode(config))
    count = config.getoption("--durations-cpu")
    times = _CPU_TIMES
    if count is None or not times:
        return
    ranked = sorted(times.items(), key=lambda kv: kv[1], reverse=True)
    terminalreporter.write_sep("=", f"slowest {count or len(ranked)} CPU durations (incl. subprocesses)")
    for nodeid, seconds in ranked[: count or None]:
        terminalreporter.write_line(f"{seconds:8.2f}s cpu  {nodeid}")
    terminalreporter.write_line(f"{sum(times.values()):8.2f}s cpu  total over {len(times)} tests")
