"""Job files: validation against the malformed examples, SI conversion, line numbers, content hash, cell files."""

import math
import re
from pathlib import Path

import numpy as np
import pytest

from kinematics.cell import Cell
from kinematics.params import load_data
from planner.jobs import JobFileError, load_job, parse_job
from planner.jobs.load import key_lines

ROOT = Path(__file__).resolve().parents[1]
BROKEN = sorted((ROOT / "examples" / "jobs" / "broken").glob("*.toml"))
GOOD = sorted((ROOT / "examples" / "jobs").glob("*.toml"))


def expectation(path: Path) -> dict:
    """The ``# expect: field=... ; line=... ; contains=a;b`` header of a broken example."""
    head = path.read_text().splitlines()[0]
    m = re.match(r"# expect: field=(.*?) ; line=(.*?) ; contains=(.*)$", head)
    assert m, f"{path.name}: no expectation header"
    return {"field": m.group(1).strip(), "line": int(m.group(2)) if m.group(2).strip() else None,
            "contains": [c for c in m.group(3).split(";") if c]}


def test_there_are_at_least_20_malformed_examples():
    assert len(BROKEN) >= 20


@pytest.mark.parametrize("path", BROKEN, ids=[p.stem for p in BROKEN])
def test_malformed_job_names_file_field_line_and_allowed_values(path):
    exp = expectation(path)
    with pytest.raises(JobFileError) as ei:
        load_job(path)
    err = ei.value
    assert str(path) in str(err)
    assert exp["field"] in err.fields, (err.fields, str(err))
    prob = next(p for p in err.problems if p.field == exp["field"])
    assert prob.line == exp["line"], str(err)
    for c in exp["contains"]:
        assert c in str(err), (c, str(err))


def test_every_problem_of_a_file_is_reported_at_once(tmp_path):
    f = tmp_path / "many.toml"
    f.write_text('[mandrel]\nkind = "yshape"\nradius = -1\n[[plies]]\nangle = 91\ntows = 0\n[timing]\ndt = 0\n')
    with pytest.raises(JobFileError) as ei:
        load_job(f)
    assert set(ei.value.fields) == {"mandrel.radius", "plies[0].angle", "plies[0].tows", "timing.dt"}
    assert [p.line for p in ei.value.problems] == [3, 5, 6, 8]


def test_missing_job_file_and_folder(tmp_path):
    with pytest.raises(JobFileError, match="not found"):
        load_job(tmp_path / "nope.toml")
    with pytest.raises(JobFileError, match="folder"):
        load_job(tmp_path)


@pytest.mark.parametrize("path", GOOD, ids=[p.stem for p in GOOD])
def test_example_jobs_are_valid(path):
    job = load_job(path)
    assert job.name and len(job.content_hash) == 64


JOB_MM = """
name = "units"
unit = "mm"
[mandrel]
kind = "cylinder"
radius = 80
length = 400
placement = [10, -20, 30, 90, 0, 45]
[[plies]]
angle = 45
tow_width = 6.35
tows = 4
r_min = 635
region = [50, 350]
[decomposition]
grid_step = 4
[timing]
layup_speed = 100
"""


def test_si_conversion_of_lengths_angles_speeds():
    spec = parse_job(JOB_MM).spec
    assert spec.mandrel.radius == pytest.approx(0.08)
    assert spec.mandrel.placement == pytest.approx((0.01, -0.02, 0.03, math.pi / 2, 0.0, math.pi / 4))
    ply = spec.plies[0]
    assert ply.angle == pytest.approx(math.pi / 4)
    assert ply.course_width == pytest.approx(4 * 6.35e-3)
    assert ply.r_min == pytest.approx(0.635)
    assert ply.region == pytest.approx([0.05, 0.35])
    assert spec.timing.layup_speed == pytest.approx(0.1)
    assert spec.decomposition.grid_step == pytest.approx(0.004)


def test_metre_files_give_the_same_job_as_millimetre_files():
    text_m = (JOB_MM.replace('unit = "mm"', 'unit = "m"').replace("radius = 80", "radius = 0.08")
              .replace("length = 400", "length = 0.4").replace("[10, -20, 30,", "[0.01, -0.02, 0.03,")
              .replace("tow_width = 6.35", "tow_width = 0.00635").replace("r_min = 635", "r_min = 0.635")
              .replace("[50, 350]", "[0.05, 0.35]").replace("layup_speed = 100", "layup_speed = 0.1")
              .replace("grid_step = 4", "grid_step = 0.004"))
    a, b = parse_job(JOB_MM).spec.model_dump(), parse_job(text_m).spec.model_dump()
    a.pop("unit"), b.pop("unit")
    flat_a, flat_b = _flatten(a), _flatten(b)
    assert flat_a.keys() == flat_b.keys()
    for k in flat_a:
        if isinstance(flat_a[k], float):
            assert flat_a[k] == pytest.approx(flat_b[k], rel=1e-12), k
        else:
            assert flat_a[k] == flat_b[k], k


def _flatten(d, prefix=""):
    out = {}
    if isinstance(d, dict):
        for k, v in d.items():
            out.update(_flatten(v, f"{prefix}.{k}"))
    elif isinstance(d, (list, tuple)):
        for i, v in enumerate(d):
            out.update(_flatten(v, f"{prefix}[{i}]"))
    else:
        out[prefix] = d
    return out


def test_range_messages_use_the_file_unit():
    with pytest.raises(JobFileError, match=r"allowed: >= 0.001 and <= 2 m/s"):
        parse_job('unit = "m"\n[mandrel]\nkind = "yshape"\n[[plies]]\n[timing]\nlayup_speed = 5\n')


def test_content_hash_follows_content_not_formatting():
    h = parse_job(JOB_MM).content_hash
    assert parse_job("# a comment\n" + JOB_MM.replace("radius = 80", "radius   =   80.0")).content_hash == h
    assert parse_job(JOB_MM.replace('name = "units"', 'name = "other"')).content_hash == h
    assert parse_job(JOB_MM.replace("radius = 80", "radius = 81")).content_hash != h
    assert parse_job(JOB_MM.replace("angle = 45", "angle = 44")).content_hash != h
    # the simulated world does not change the plans: a finished job is not re-planned for it
    assert parse_job('truth = "uncalibrated"\n' + JOB_MM).content_hash == h


def test_mesh_content_is_part_of_the_hash(tmp_path):
    mesh = tmp_path / "part.stl"
    mesh.write_text("solid a\nendsolid a\n")
    text = '[mandrel]\nkind = "mesh"\npath = "part.stl"\n[[plies]]\n'
    f = tmp_path / "job.toml"
    f.write_text(text)
    h1 = load_job(f).content_hash
    mesh.write_text("solid b\nendsolid b\n")
    assert load_job(f).content_hash != h1
    assert Path(load_job(f).spec.mandrel.path) == mesh


def test_key_lines_maps_tables_arrays_and_dotted_keys():
    text = 'a = 1\n[t]\nb.c = 2\n[[p]]\nx = 1\n[[p]]\n\nx = 2\n[t.u]\nk = "v"\n'
    lines = key_lines(text)
    assert lines[("a",)] == 1
    assert lines[("t",)] == 2
    assert lines[("t", "b", "c")] == 3
    assert lines[("p", 0, "x")] == 5
    assert lines[("p", 1, "x")] == 8
    assert lines[("t", "u", "k")] == 10


def test_cell_file_builds_the_same_cell_as_the_builtin_entry(tmp_path):
    raw = load_data("cells")["default"]
    lines = [f'robot = "{raw["robot"]}"', f'platform = "{raw["platform"]}"']
    for k in ("world_robot", "world_platform", "top_mandrel", "flange_roller"):
        lines.append(f"{k} = {list(raw[k])}")
    lines.append("[spindle]")
    lines += [f"{k} = {v}" for k, v in raw["spindle"].items()]
    (tmp_path / "mycell.toml").write_text("\n".join(lines) + "\n")
    f = tmp_path / "job.toml"
    f.write_text('[cell]\nfile = "mycell.toml"\n[mandrel]\nkind = "yshape"\n[[plies]]\n')
    cell = load_job(f).build_cell()
    ref = Cell.default()
    assert cell.name == "mycell"
    for k in ("T_world_robot", "T_world_platform", "T_top_mandrel", "T_flange_roller"):
        np.testing.assert_allclose(getattr(cell, k), getattr(ref, k), atol=1e-15)
    q = ref.robot.home + 0.1
    np.testing.assert_allclose(cell.roller_in_mandrel(q, ref.pose_home, 0.3), ref.roller_in_mandrel(q, ref.pose_home, 0.3))
    assert cell.spindle == ref.spindle


def test_unknown_builtin_cell_lists_the_known_ones():
    with pytest.raises(JobFileError, match=r"allowed values: default, denso_bowl") as ei:
        parse_job('[cell]\nname = "kuka"\n[mandrel]\nkind = "yshape"\n[[plies]]\n')
    assert ei.value.fields == ["cell.name"]
    assert ei.value.problems[0].line == 2


def test_job_file_error_is_a_value_error():
    with pytest.raises(ValueError):
        parse_job("[mandrel]\n")


# ------------------------------------------------------------------------------------------------ guards
CYL = '[mandrel]\nkind = "cylinder"\nradius = {r}\nlength = {L}\n[[plies]]\nangle = 45\n{ply}\n[timing]\n{timing}\n'


@pytest.mark.parametrize("line, field, allowed", [
    ("layup_speed = 0.0001", "timing.layup_speed", ">= 1 and <= 2000 mm/s"),   # the 3.9 GiB typo
    ("dt = 1", "timing.dt", ">= 0.001 and <= 0.008 s"),                          # coarser than the controller
    ("dt = 0.0001", "timing.dt", ">= 0.001 and <= 0.008 s"),
])
def test_physically_meaningless_timing_is_refused(line, field, allowed):
    with pytest.raises(JobFileError) as ei:
        parse_job(CYL.format(r=50, L=300, ply="", timing=line))
    assert field in ei.value.fields and allowed in str(ei.value)


def test_a_waypoint_step_finer_than_a_tenth_of_a_mm_is_refused():
    with pytest.raises(JobFileError) as ei:
        parse_job(CYL.format(r=50, L=300, ply="step = 0.001", timing=""))
    assert "plies[0].step" in ei.value.fields and ">= 0.1 and <= 1000 mm" in str(ei.value)


def test_schema_period_is_the_controller_period():
    from planner.jobs.schema import CONTROL_PERIOD_S
    from planner.plan import CONTROL_PERIOD

    assert CONTROL_PERIOD_S == CONTROL_PERIOD == 0.008


def _plan_job_error(text: str) -> JobFileError:
    from planner.pipeline import plan_job

    with pytest.raises(JobFileError) as ei:
        plan_job(parse_job(text))
    return ei.value


def test_resource_guards_stop_a_job_before_planning_and_say_what_to_change():
    # 64 tows of 1 in: a 1.6 m course on a 100 mm cylinder
    err = _plan_job_error(CYL.format(r=50, L=300, ply="tows = 64\ntow_width = 25.4", timing=""))
    assert "plies[0].tows" in err.fields and "at most 50 mm" in str(err) and "1626 mm" in str(err)
    # 0.1 mm waypoints on a 3 m mandrel: ~100 000 waypoints per course, before any course is made
    err = _plan_job_error(CYL.format(r=500, L=3000, ply="step = 0.1", timing=""))
    assert "plies[0].step" in err.fields and "more than the 50,000 allowed" in str(err)
    m = re.search(r"use step >= ([\d.]+) mm", str(err))
    from planner.jobs.guards import course_length_bound

    bound = course_length_bound((1.0, 1.0, 3.0))       # the cylinder's box: 1 x 1 x 3 m
    assert float(m.group(1)) == pytest.approx(bound / 50_000 * 1e3, rel=1e-3)


def test_guard_arithmetic():
    from planner.jobs import guards

    assert guards.samples_problem(0.5, 0.05, 0.008) == ""                      # 1250 samples
    why = guards.samples_problem(1.0, 0.001, 0.001)                            # 1 m at 1 mm/s, 1 ms: 1e6 samples
    assert "1,000,000 samples" in why and "layup_speed >= 2 mm/s" in why
    assert guards.memory_problem(1000, limit=10 ** 9) == ""
    why = guards.memory_problem(10 ** 6, limit=2 ** 30)                        # 1e6 x 4 KiB = 3.8 GiB
    assert "3.81 GiB" in why and "1.00 GiB" in why
    assert guards.width_problem(0.0254, (0.1, 0.1, 0.3)) == ""
    assert guards.width_problem(0.051, (0.1, 0.1, 0.3)) != ""
    assert guards.width_problem(0.3, (1.0, 1.0, 0.0)) == ""                   # a flat plate: its two extents
    assert 0 < guards.memory_limit() <= guards.MAX_JOB_BYTES


def test_error_messages_name_the_value_and_the_region():
    with pytest.raises(JobFileError) as ei:
        parse_job('[cell]\nname = "nosuch"\n[mandrel]\nkind = "yshape"\n[[plies]]\n')
    assert "'nosuch' is not a built-in cell" in str(ei.value) and "{value" not in str(ei.value)
    err = _plan_job_error(CYL.format(r=50, L=300, ply="region = [1000, 1200]", timing=""))
    assert "plies[0].region" in err.fields and "the mandrel spans" in str(err) and "first_course" not in str(err)


def test_a_corrupt_stl_is_named_as_such(tmp_path):
    from planner.pipeline import plan_job

    (tmp_path / "part.stl").write_bytes(bytes(range(256)) * 12)      # 3072 bytes that are no STL
    f = tmp_path / "job.toml"
    f.write_text('[mandrel]\nkind = "mesh"\npath = "part.stl"\n[[plies]]\n')
    with pytest.raises(JobFileError) as ei:
        plan_job(load_job(f))
    msg = str(ei.value)
    assert "part.stl" in msg and "not a valid STL file" in msg and "3072" in msg
    assert "charset_normalizer" not in msg and "ModuleNotFoundError" not in msg
