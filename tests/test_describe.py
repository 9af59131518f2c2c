"""``vimpc describe``: settings read from signatures and docstrings, text and JSON."""

import inspect
import json
from pathlib import Path

import pytest

from vimpc import cli, describe
from vimpc.planners import PLANNERS
from vimpc.tasks import TASKS

PENDULUM = Path(__file__).resolve().parents[1] / "examples" / "pendulum.py"
ALL = [(kind, name) for kind, names in describe.names().items() for name in names]


def run(capsys, *argv):
    code = cli.main(list(argv))
    out = capsys.readouterr()
    return code, out.out, out.err


def _documented(*, plain, wrapped, shared_a=1, shared_b=2, missing=None):
    """A summary line.

    More text.

    Args:
        plain: one line, with ``literal`` and :func:`vimpc.describe.describe`.
        wrapped: a meaning that
            goes on over two lines.
        shared_a, shared_b: one meaning for both.

    Returns:
        Nothing.
    """
    del plain, wrapped, shared_a, shared_b, missing


def test_the_args_section_is_parsed_to_one_line_each():
    meanings = describe.docstring_section(_documented)
    assert meanings == {
        "plain": "one line, with literal and vimpc.describe.describe.",
        "wrapped": "a meaning that goes on over two lines.",
        "shared_a": "one meaning for both.",
        "shared_b": "one meaning for both.",
    }
    assert describe.docstring_section(_documented, "Attributes") == {}
    assert describe.summary(_documented) == "A summary line."
    rows = describe.signature_settings(_documented)
    assert [r["name"] for r in rows] == [
        "plain",
        "wrapped",
        "shared_a",
        "shared_b",
        "missing",
    ]
    assert rows[0]["required"] and rows[0]["default"] is None
    assert rows[2]["default"] == 1 and not rows[2]["required"]
    assert rows[4]["meaning"] == ""  # undocumented: empty, never invented


@pytest.mark.parametrize("kind, name", ALL)
def test_every_setting_of_every_name_has_a_type_default_and_meaning(kind, name):
    desc = describe.describe(name, kind)
    assert desc["kind"] == kind and desc["name"] == name and desc["summary"]
    rows = desc["fields"] if kind == "task" else desc["settings"]
    assert rows
    for row in rows:
        assert row["meaning"], (name, row["name"])
        assert row["type"], (name, row["name"])
    # JSON-safe: no NaN, no objects.
    json.dumps(desc, allow_nan=False)


@pytest.mark.parametrize("name", sorted(PLANNERS))
def test_planner_settings_are_the_factory_signature(name):
    desc = describe.describe(name)
    assert [r["name"] for r in desc["settings"]] == list(
        inspect.signature(PLANNERS[name]).parameters
    )


def test_planner_description():
    desc = describe.describe("cem")
    rows = {r["name"]: r for r in desc["settings"]}
    assert rows["horizon"]["required"] and rows["horizon"]["type"] == "int"
    assert rows["num_samples"]["default"] == 500
    assert rows["num_samples"]["meaning"] == "K, sequences per iteration."
    assert desc["factory"] == "vimpc.planners.presets.cem"
    assert "pointmass_obstacles" in desc["tuned_tasks"]
    plc = describe.describe("svmpc_plc")
    assert {r["name"]: r["default"] for r in plc["settings"]}["likelihood"] == "plc"
    assert plc["factory"].startswith("functools.partial(vimpc.planners.svmpc.svmpc")
    assert plc["summary"].startswith("SV-MPC with the probability-of-low-cost")


def test_task_description_has_fields_and_tuning():
    desc = describe.describe("pointmass_wall")
    fields = {f["name"]: f for f in desc["fields"]}
    assert fields["horizon"]["default"] == 30 and fields["horizon"]["type"] == "int"
    assert fields["wall_x"]["meaning"] == "the wall's abscissa."
    assert desc["tuning"]["smc_sir"]["horizon"] == 50
    assert "resampling" not in desc["tuning"]["smc_sis"]
    assert (desc["state_dim"], desc["action_dim"], desc["is_jax"]) == (3, 2, True)
    motion = describe.describe("motion_planning_2d")
    assert motion["tuning"]["svtrajopt"]["optimizer"].startswith("<GradientTransf")


def test_a_module_reference_is_described_as_a_task():
    desc = describe.describe(f"{PENDULUM}:pendulum")
    fields = {f["name"]: f for f in desc["fields"]}
    assert desc["task_name"] == "pendulum" and desc["tuning"] == {}
    assert fields["horizon"]["default"] == 50
    assert not fields["state_dim"]["settable"]


def test_reproduction_and_bench_settings_name_their_flags():
    rep = describe.describe("smcp-toy")
    assert rep["function"] == "vimpc.experiments.smcp_toy:run"
    assert {r["name"]: r["flag"] for r in rep["settings"]} == {
        "quick": "--quick",
        "out_dir": "--out",
        "seed": "--seed",
    }
    bench = describe.describe("mppi_pointmass_k1000_h30")
    assert bench["summary"] == "MPPI, 1000 samples, horizon 30."
    rows = {r["name"]: r for r in bench["settings"]}
    assert rows["repeats"]["default"] == 20 and rows["repeats"]["flag"] == "--repeats"


def test_cli_text_and_json(capsys):
    code, out, _ = run(capsys, "describe", "cem")
    lines = out.splitlines()
    assert code == 0 and lines[0].startswith("planner cem: CEM:")
    assert any(
        line.split()[:3] == ["num_samples", "int", "500"] and "K, sequences" in line
        for line in lines
    )
    assert lines[-1].startswith("tuned for tasks (vimpc.tuning): ant,")
    code, out, _ = run(capsys, "describe", "planar_nav")
    assert code == 0 and "  svmpc: num_particles=32, samples_per_particle=8" in out
    code, out, _ = run(capsys, "describe", "planar_nav", "--json")
    assert code == 0 and json.loads(out)["tuning"]["mppi"]["temperature"] == 1e3
    code, out, _ = run(capsys, "describe", "svmpc-table6", "--json")
    assert code == 0 and json.loads(out)["kind"] == "reproduction"


@pytest.mark.parametrize(
    "argv, needle",
    [
        (("describe", "nope"), "unknown name 'nope'; valid planners: cem,"),
        (("describe", "nope"), "; bench cases: mppi_pointmass_k1000_h30"),
        (("describe", "cem", "--kind", "task"), "valid tasks: ant,"),
        (("describe", "no_module_here:x"), "no_module_here"),
        (("describe", "cem", "--kind", "nope"), "invalid choice"),
    ],
)
def test_bad_names_exit_2_with_one_line(capsys, argv, needle):
    code, out, err = run(capsys, *argv)
    lines = [line for line in err.splitlines() if line.startswith("vimpc: error")]
    assert code == 2 and out == "" and len(lines) == 1 and needle in lines[0]


def test_a_name_of_two_kinds_needs_kind(capsys, monkeypatch):
    monkeypatch.setitem(TASKS, "cem", TASKS["pointmass_obstacles"])
    code, _, err = run(capsys, "describe", "cem")
    assert code == 2 and "'cem' is a planner and a task; pass --kind planner" in err
    code, out, _ = run(capsys, "describe", "cem", "--kind", "task", "--json")
    assert code == 0 and json.loads(out)["kind"] == "task"
