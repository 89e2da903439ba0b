"""Gain lookup tables: the thesis's cells, the file formats, bad input (issue 6)."""
from __future__ import annotations

import hashlib
import json
import shutil
import struct
import subprocess
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from twrctl import tables
from twrctl.cli.main import app
from twrctl.io.schema.scenario import load
from twrctl.sim.setup import build_table, problem_from_scenario

ROOT = Path(__file__).resolve().parents[1]
ROBOT_A = ROOT / "scenarios" / "robot" / "twr-ev3-freezing-A.yaml"
ROBOT_AB = ROOT / "scenarios" / "robot" / "twr-ev3-freezing-AB.yaml"
runner = CliRunner()


def table_for(form: str, what: str = "gains", **kw) -> tables.LookupTable:
    # the thesis's tables (B3.x) are the continuous design's (the robot scenarios: discrete)
    sc = load(ROBOT_A, [f"model={form}", "implementation.design=continuous"])
    return build_table(sc, what=what, **kw)


@pytest.fixture(scope="module")
def model_a():
    return table_for("A")


def cell(t: tables.LookupTable, x3: float, x4: float) -> np.ndarray:
    i = int(np.flatnonzero(t.x3_deg == x3)[0])
    j = int(np.flatnonzero(t.x4_deg_s == x4)[0])
    return t.gains[i, j]


def assert_printed(t, x3, x4, printed):
    """The thesis prints two decimals: ours must round to the printed numbers."""
    got = cell(t, x3, x4)[:len(printed)]
    assert np.all(np.abs(got - np.asarray(printed)) <= 0.005 + 1e-9), (x3, x4, got, printed)


# ------------------------------------------------------------------ the thesis's tables

# Table B3.1 (Model A): K1..K4 at (pitch deg, rate deg/s)
B31 = {(-20, -130): [-1.39, -1.45, -61.36, -7.47], (-20, 130): [-1.39, -1.45, -62.31, -7.49],
       (-20, -120): [-1.39, -1.45, -61.40, -7.47], (-20, 10): [-1.39, -1.45, -61.87, -7.48],
       (-19, -130): [-1.39, -1.45, -61.19, -7.44], (-19, 125): [-1.39, -1.45, -62.07, -7.46],
       (0, -130): [-1.39, -1.45, -59.85, -7.17], (0, 5): [-1.39, -1.45, -59.85, -7.17],
       (19, -130): [-1.39, -1.45, -62.09, -7.46], (20, 130): [-1.39, -1.45, -61.36, -7.47],
       (20, -10): [-1.39, -1.45, -61.87, -7.48]}
# Table B3.3 (Model AB: Model A within 10 deg, Model B beyond)
B33 = {(-20, -130): [-1.38, -1.42, -54.37, -7.39], (-20, 130): [-1.38, -1.43, -61.50, -7.43],
       (-20, 0): [-1.38, -1.43, -57.58, -7.42], (-19, -130): [-1.38, -1.42, -54.00, -7.36],
       (-19, 130): [-1.38, -1.43, -61.49, -7.40], (0, -130): [-1.39, -1.45, -59.85, -7.17],
       (0, 130): [-1.39, -1.45, -59.85, -7.17], (19, 130): [-1.38, -1.42, -54.00, -7.36],
       (20, 130): [-1.38, -1.42, -54.37, -7.39], (20, -130): [-1.38, -1.43, -61.50, -7.43]}
# Table B3.5 (EKF, Model A) and B3.6 (Model B): P31..P34
B35 = {(-20, -130): [0.08, 0.14, 4.12, 0.70], (-20, 130): [0.08, 0.13, 4.06, 0.68],
       (-20, -10): [0.08, 0.14, 4.09, 0.69], (0, 0): [0.08, 0.14, 4.12, 0.69],
       (19, -130): [0.08, 0.13, 4.07, 0.68], (20, 130): [0.08, 0.14, 4.12, 0.70]}
B36 = {(-20, -130): [0.03, 0.14, 4.18, 0.65], (-20, 130): [-0.05, 0.11, 5.62, 0.65],
       (-20, -10): [-0.01, 0.13, 4.01, 0.66], (-20, 5): [-0.02, 0.13, 4.11, 0.66],
       (19, -130): [-0.06, 0.11, 5.74, 0.65], (20, 10): [-0.01, 0.13, 4.01, 0.66]}


def test_table_b3_1_model_a(model_a):
    assert model_a.shape == (41, 53, 4)
    assert model_a.gain_names == ["K1", "K2", "K3", "K4"]
    for (x3, x4), printed in B31.items():
        assert_printed(model_a, x3, x4, printed)
    assert model_a.K5 == pytest.approx(-0.5, abs=1e-9)  # the fixed K5 of the thesis
    # the thesis code's linear gain sits at the upright (Gyroboy_5s scripts)
    assert cell(model_a, 0, 0) == pytest.approx([-1.3908, -1.4487, -59.8476, -7.1681], abs=1e-4)


def test_model_a_symmetry(model_a):
    """K(x3, x4) = K(-x3, -x4) (MODEL_NOTES)."""
    np.testing.assert_allclose(model_a.gains, model_a.gains[::-1, ::-1], rtol=1e-9)


def test_table_b3_3_model_ab():
    t = table_for("AB")
    for (x3, x4), printed in B33.items():
        assert_printed(t, x3, x4, printed)


def test_model_b_fails_exactly_at_pitch_zero():
    """Model B divides by x3 (eq. 6.34): no gain at pitch 0 unless the rate is 0 too
    (the thesis set that row to zero by hand, Table B3.2)."""
    with pytest.raises(tables.TableBuildError) as ei:
        table_for("B")
    bad = {(f.x3_deg, f.x4_deg_s) for f in ei.value.failures}
    assert bad == {(0.0, float(v)) for v in range(-130, 131, 5) if v != 0}
    assert "Model B divides by the pitch" in str(ei.value)
    t = ei.value.table
    assert_printed(t, -20, -130, [-1.38, -1.42, -54.37, -7.39])  # Table B3.2
    assert_printed(t, -19, -130, [-1.38, -1.42, -54.00, -7.36])


def test_ekf_row_tables_b3_5_and_b3_6():
    ta = table_for("A", "ekf-row")
    assert ta.gain_names == ["P31", "P32", "P33", "P34"] and ta.K5 is None
    for (x3, x4), printed in B35.items():
        assert_printed(ta, x3, x4, printed)
    tb = table_for("B", "ekf-row", allow_failures=True)
    for (x3, x4), printed in B36.items():
        assert_printed(tb, x3, x4, printed)


def test_table_b3_7_is_the_model_a_filter():
    """Table B3.7 ("Model AB") prints Model A's numbers at +-20 deg (B3.5), not Model
    B's (B3.6): the thesis's EKF table kept Model A. Ours follows the model form."""
    ta = table_for("A", "ekf-row")
    tab = table_for("AB", "ekf-row")
    assert_printed(ta, -20, -130, [0.08, 0.14, 4.12, 0.70])  # B3.7 first cell
    assert abs(cell(tab, -20, -130)[2] - 4.12) > 0.05
    np.testing.assert_allclose(cell(tab, 5, 5), cell(ta, 5, 5))


# ------------------------------------------------------------------ formats

def test_csv_is_the_thesis_165_by_54_layout(model_a, tmp_path):
    out = tables.write(tmp_path / "k.csv", model_a)
    rows = [line.split(",") for line in out.read_text().splitlines()]
    assert len(rows) == 165 and {len(r) for r in rows} == {54}
    M = np.array(rows, dtype=float)
    assert M[0, 0] == 0 and list(M[0, 1:4]) == [-130, -125, -120] and M[0, -1] == 130
    assert list(M[1:6, 0]) == [-20, -20, -20, -20, -19] and M[-1, 0] == 20
    # rows 2..5 are K1..K4 at x3 = -20 over the rates (Table B3.4)
    np.testing.assert_array_equal(M[1:5, 1:].T, model_a.gains[0])
    assert M[3, 1] == pytest.approx(-61.36, abs=0.005)


@pytest.mark.parametrize("fmt", tables.READABLE)
def test_round_trip(model_a, tmp_path, fmt):
    path = tables.write(tmp_path / f"k.{tables.EXTENSIONS[fmt]}", model_a, fmt)
    back = tables.read(path)
    np.testing.assert_array_equal(back.gains, model_a.gains)
    np.testing.assert_array_equal(back.x3_deg, model_a.x3_deg)
    np.testing.assert_array_equal(back.x4_deg_s, model_a.x4_deg_s)
    assert back.gain_names == model_a.gain_names
    if fmt == "tidy":  # one row per cell, the units in the header
        assert back.meta["units"] == {k: v for k, v in model_a.meta["units"].items()
                                      if k != "K5"}
    if fmt not in ("csv", "tidy"):  # the numeric layouts carry no metadata
        assert back.K5 == model_a.K5
        for k in ("system", "controller", "model", "scenario_sha256", "period_s", "units"):
            assert back.meta[k] == model_a.meta[k], k
        assert back.meta["units"]["K3"] == "V/rad"


@pytest.mark.parametrize("fmt", ["bin", "c"])
def test_float32_round_trip(model_a, tmp_path, fmt):
    path = tables.write(tmp_path / f"k.{tables.EXTENSIONS[fmt]}", model_a, fmt, dtype="float32")
    back = tables.read(path)
    np.testing.assert_allclose(back.gains, model_a.gains, rtol=1e-7)
    if fmt == "bin":
        assert path.stat().st_size < 40_000  # 41 x 53 x 4 x 4 bytes plus a small header


def test_json_is_readable_without_numpy(model_a, tmp_path):
    """The on-robot program (Python 3.5, no numpy) can read and verify the JSON."""
    doc = json.loads(tables.write(tmp_path / "k.json", model_a).read_text())
    assert doc["format"] == "twrctl-lut" and doc["version"] == 1
    assert doc["grid"] == {"x3_deg": {"lo": -20.0, "hi": 20.0, "step": 1.0},
                           "x4_deg_s": {"lo": -130.0, "hi": 130.0, "step": 5.0}}
    assert doc["gains"] == ["K1", "K2", "K3", "K4"] and doc["K5"] == model_a.K5
    flat = [v for row in doc["table"] for cellv in row for v in cellv]
    assert len(doc["table"]) == 41 and len(doc["table"][0]) == 53 and len(flat) == 41 * 53 * 4
    digest = hashlib.sha256(struct.pack("<%dd" % len(flat), *flat)).hexdigest()
    assert digest == doc["sha256"]
    assert doc["table"][0][0][2] == pytest.approx(-61.36, abs=0.005)


def test_c_header_compiles_and_looks_up(model_a, tmp_path):
    cc = shutil.which("cc") or shutil.which("gcc")
    if cc is None:
        pytest.skip("no C compiler")
    tables.write(tmp_path / "k.h", model_a, "c")
    (tmp_path / "m.c").write_text(
        '#include <stdio.h>\n#include "k.h"\nint main(void) { double k[TWR_LUT_NG];\n'
        "  twr_lut_nearest(-20.2, -131.0, k); printf(\"%.10f\\n\", k[2]);\n"
        "  twr_lut_nearest(0.5, 2.5, k); printf(\"%.10f\\n\", k[2]);\n"
        "  twr_lut_bilinear(-19.5, -127.5, k); printf(\"%.10f\\n\", k[2]); return 0; }\n")
    subprocess.run([cc, "-std=c99", "-Wall", "-Wextra", "-Werror", "-o", str(tmp_path / "m"),
                    str(tmp_path / "m.c"), "-lm"], check=True, cwd=tmp_path)
    got = [float(v) for v in subprocess.run([str(tmp_path / "m")], capture_output=True,
                                            text=True, check=True).stdout.split()]
    want = [tables.lookup(model_a, -20.2, -131.0)[2], tables.lookup(model_a, 0.5, 2.5)[2],
            tables.lookup(model_a, -19.5, -127.5, "bilinear")[2]]
    assert got == pytest.approx(want, abs=1e-9)
    assert got[1] == pytest.approx(cell(model_a, 1, 5)[2])  # ties go up, as the thesis


C89 = ["-std=c89", "-pedantic", "-Wall", "-Wextra", "-Werror"]


def test_two_c89_tables_in_one_program(model_a, tmp_path):
    """Model A (float64) and Model AB (float32, another grid) with their own prefixes,
    defined in one translation unit and called from another, under -std=c89 -pedantic."""
    cc = shutil.which("gcc") or shutil.which("cc")
    if cc is None:
        pytest.skip("no C compiler")
    ab = build_table(load(ROBOT_AB), x3=(-10, 10, 2), x4=(-100, 100, 10))
    tables.write(tmp_path / "a.h", model_a, "c", prefix="ev3_a")
    tables.write(tmp_path / "ab.h", ab, "c", prefix="ev3_ab", dtype="float32")
    (tmp_path / "tables.c").write_text('#include "a.h"\n#include "ab.h"\n')
    (tmp_path / "main.c").write_text(
        "#include <stdio.h>\n#define EV3_A_DECLARATIONS_ONLY\n#define EV3_AB_DECLARATIONS_ONLY\n"
        '#include "a.h"\n#include "ab.h"\n'
        "int main(void) {\n  double ka[EV3_A_NG]; float kb[EV3_AB_NG];\n"
        "  ev3_a_nearest(0.5, 2.5, ka); ev3_ab_bilinear(3.0, -25.0, kb);\n"
        '  printf("%.10f %.10f %d %d\\n", ka[2], (double)kb[2], EV3_A_N3, EV3_AB_N3);\n'
        "  return 0;\n}\n")
    subprocess.run([cc, *C89, "-o", "m", "main.c", "tables.c", "-lm"], check=True,
                   cwd=tmp_path, capture_output=True)
    out = subprocess.run([str(tmp_path / "m")], capture_output=True, text=True,
                         check=True).stdout.split()
    assert float(out[0]) == pytest.approx(tables.lookup(model_a, 0.5, 2.5)[2], abs=1e-9)
    ab32 = tables.read(tmp_path / "ab.h")
    assert float(out[1]) == pytest.approx(tables.lookup(ab32, 3.0, -25.0, "bilinear")[2],
                                          rel=1e-6)
    assert out[2:] == ["41", "11"]
    # the old, fixed-prefix C99 header failed exactly these flags: keep them biting
    bad = (tmp_path / "a.h").read_text().replace("  int k;\n", "").replace(
        "for (k = 0;", "for (int k = 0;", 1)
    (tmp_path / "bad.h").write_text(bad)
    (tmp_path / "b.c").write_text('#include "bad.h"\n')
    r = subprocess.run([cc, *C89, "-c", "b.c"], cwd=tmp_path, capture_output=True, text=True)
    assert r.returncode != 0 and "for" in r.stderr


def test_tidy_csv_reads_in_pandas_with_units_in_the_header(model_a, tmp_path):
    pd = pytest.importorskip("pandas")
    path = tables.write(tmp_path / "k.tidy.csv", model_a)  # the format from the suffix
    df = pd.read_csv(path)
    assert df.shape == (41 * 53, 6) == (2173, 6)  # docs/guide/tables.md: 2173 x 6
    assert list(df.columns) == ["pitch [deg]", "pitch_rate [deg/s]", "K1 [V/rad]",
                                "K2 [V/(rad/s)]", "K3 [V/rad]", "K4 [V/(rad/s)]"]
    row = df[(df["pitch [deg]"] == 1) & (df["pitch_rate [deg/s]"] == 5)]
    np.testing.assert_array_equal(row.iloc[0, 2:].to_numpy(float), cell(model_a, 1, 5))
    thesis = pd.read_csv(tables.write(tmp_path / "k.csv", model_a), header=None)
    assert thesis.shape == (165, 54)  # the thesis's layout stays beside it


def test_mat_table(model_a, tmp_path):
    sio = pytest.importorskip("scipy.io")
    r = runner.invoke(app, ["lut", str(ROBOT_A), "-f", "mat", "-o", str(tmp_path / "k.mat"),
                            "--json"])
    assert r.exit_code == 0, r.output
    assert json.loads(r.stdout)["format"] == "mat"
    m = sio.loadmat(tmp_path / "k.mat", simplify_cells=True)
    r = runner.invoke(app, ["lut", str(ROBOT_A), "-o", str(tmp_path / "k.json")])
    assert r.exit_code == 0, r.output
    ref = tables.read(tmp_path / "k.json")  # the same table, read back from JSON
    np.testing.assert_array_equal(m["gains"], ref.gains)
    np.testing.assert_array_equal(m["x4_deg_s"], ref.x4_deg_s)
    assert list(m["gain_names"]) == ["K1", "K2", "K3", "K4"] and m["units"]["K3"] == "V/rad"
    assert m["sha256"] == ref.sha256() and m["K5"] == pytest.approx(ref.K5)


@pytest.mark.parametrize("prefix", ["9lut", "my-lut", "", "a" * 40])
def test_bad_c_prefix_is_refused(tmp_path, prefix):
    r = runner.invoke(app, ["lut", str(ROBOT_A), "-o", str(tmp_path / "k.h"), "--prefix",
                            prefix])
    assert r.exit_code == 2 and "C identifier" in r.output
    assert not list(tmp_path.iterdir())


@pytest.mark.parametrize("fmt", ["json", "bin", "c"])
def test_corrupt_file_is_refused(model_a, tmp_path, fmt):
    path = tables.write(tmp_path / f"k.{tables.EXTENSIONS[fmt]}", model_a, fmt)
    data = bytearray(path.read_bytes())
    if fmt == "bin":
        data[-3] ^= 0x40
    else:
        text = data.decode()
        pos = text.index("-61.36")
        data = bytearray((text[:pos] + "-71.36" + text[pos + 6:]).encode())
    path.write_bytes(bytes(data))
    with pytest.raises(tables.LutError, match="checksum mismatch"):
        tables.read(path)


def test_truncated_and_foreign_files(model_a, tmp_path):
    path = tables.write(tmp_path / "k.bin", model_a)
    path.write_bytes(path.read_bytes()[:-8])
    with pytest.raises(tables.LutError, match="header says"):
        tables.read(path)
    (tmp_path / "x.json").write_text('{"format": "other"}')
    with pytest.raises(tables.LutError, match="not a twrctl table"):
        tables.read(tmp_path / "x.json")
    (tmp_path / "x.csv").write_text("0,1,2\n5,1\n")
    with pytest.raises(tables.LutError, match="rectangular"):
        tables.read(tmp_path / "x.csv")
    with pytest.raises(tables.LutError, match="not found"):
        tables.read(tmp_path / "missing.json")


def test_non_finite_table_is_not_written(model_a, tmp_path):
    bad = tables.LookupTable(model_a.x3_deg, model_a.x4_deg_s, model_a.gains.copy(),
                         model_a.gain_names, model_a.K5, dict(model_a.meta))
    bad.gains[3, 7, 1] = np.nan
    with pytest.raises(tables.LutError, match=r"K2 at pitch -17 deg, rate -95 deg/s"):
        tables.write(tmp_path / "k.json", bad)
    assert not list(tmp_path.iterdir())


# ------------------------------------------------------------------ lookups, errors

def test_lookup_rules(model_a):
    g = model_a.gains
    assert tables.lookup(model_a, 0.49, 2.4) == pytest.approx(g[20, 26])
    assert tables.lookup(model_a, 0.5, 2.5) == pytest.approx(g[21, 27])  # ties up
    assert tables.lookup(model_a, 45.0, -400.0) == pytest.approx(g[40, 0])  # clamped
    assert tables.lookup(model_a, 45.0, -400.0, "bilinear") == pytest.approx(g[40, 0])
    for i, j in ((0, 0), (17, 33), (40, 52)):  # bilinear hits the nodes
        assert tables.lookup(model_a, model_a.x3_deg[i], model_a.x4_deg_s[j], "bilinear") == \
            pytest.approx(g[i, j], abs=1e-12)
    # and is exact on a bilinear function
    X3, X4 = np.meshgrid(model_a.x3_deg, model_a.x4_deg_s, indexing="ij")
    f = tables.LookupTable(model_a.x3_deg, model_a.x4_deg_s, (1 + 2 * X3 - X4 + 0.5 * X3 * X4)
                       [..., None], ["K1"])
    assert tables.lookup(f, 3.3, -41.0, "bilinear")[0] == pytest.approx(
        1 + 6.6 + 41 + 0.5 * 3.3 * -41.0)


def test_interpolation_error(model_a):
    pr = problem_from_scenario(load(ROBOT_A, ["implementation.design=continuous"]))
    e = tables.interpolation_error(model_a, pr)
    assert e["points"] == 81 * 105 - 41 * 53 and e["skipped_points"] == 0
    for near, bil in zip(e["nearest"], e["bilinear"]):
        assert 0 < bil["max_abs_si"] < near["max_abs_si"]
    k3 = e["nearest"][2]
    assert 0.05 < k3["max_abs_si"] < 0.5 and abs(k3["x3_deg"]) == 19.5  # where K3 varies most
    # Model AB: the switch at 10 deg is a jump no lookup can follow
    ab = build_table(load(ROBOT_AB))
    eab = tables.interpolation_error(ab, problem_from_scenario(load(ROBOT_AB)))
    assert abs(eab["nearest"][2]["x3_deg"]) == 10.5 and eab["nearest"][2]["max_abs_si"] > 5


# ------------------------------------------------------------------ bad input

@pytest.mark.parametrize("text,msg", [("1:20:1", "does not include 0"),
                                      ("-130:130:7", "does not divide"),
                                      ("20:-20:1", "inverted"), ("-20:20", "LO:HI:STEP"),
                                      ("-20:20:0", "step must be > 0")])
def test_parse_axis_errors(text, msg):
    with pytest.raises(ValueError, match=msg):
        tables.parse_axis(text, "--x3")


def test_build_rejects_grid_without_upright():
    with pytest.raises(tables.LutError, match="does not include 0"):
        build_table(load(ROBOT_A), x3=(-20.5, 19.5, 1.0))


def test_cli_writes_and_reports(tmp_path):
    out = tmp_path / "a.json"
    r = runner.invoke(app, ["lut", str(ROBOT_A), "-o", str(out), "--json"])
    assert r.exit_code == 0, r.output
    s = json.loads(r.stdout)
    assert s["shape"] == [41, 53, 4] and s["size_bytes"] == out.stat().st_size
    assert s["ram_python_bytes"] < s["ram_budget_bytes"] == 64 * 1024 * 1024
    assert "SD card" in s["storage"] and s["design"] == "discrete"
    assert s["period"]["period_s"] == 0.015 and s["period"]["holds"]
    assert set(s["sizes_by_format_bytes"]) == {"csv", "tidy", "json", "bin", "c"}
    assert s["grid"] == {"x3_deg": {"lo": -20.0, "hi": 20.0, "step": 1.0},
                         "x4_deg_s": {"lo": -130.0, "hi": 130.0, "step": 5.0}}
    assert s["interpolation_error"]["bilinear"][2]["max_abs_si"] < \
        s["interpolation_error"]["nearest"][2]["max_abs_si"]
    assert tables.read(out).sha256() == s["sha256"]
    r = runner.invoke(app, ["lut", str(ROBOT_A), "-o", str(tmp_path / "k.csv"), "--k5",
                            "--x3", "-4:4:2", "--x4", "-10:10:5"])
    assert r.exit_code == 0, r.output
    assert "wrote" in r.stdout and "SD card" in r.stdout and "flash" not in r.stdout
    assert len((tmp_path / "k.csv").read_text().splitlines()) == 1 + 5 * 5


@pytest.mark.parametrize("args,msg", [
    (["--set", "model=B"], "(0, -130)"), (["--x3", "1:20:1"], "does not include 0"),
    (["--x4", "-130:130:7"], "does not divide"), (["--format", "xls"], "--format"),
    (["-o", "{tmp}/k.txt"], "extension")])
def test_cli_bad_input_writes_nothing(tmp_path, args, msg):
    args = [a.replace("{tmp}", str(tmp_path)) for a in args]
    if "-o" not in args:
        args += ["-o", str(tmp_path / "k.json")]
    r = runner.invoke(app, ["lut", str(ROBOT_A), *args])
    assert r.exit_code == 2 and msg in r.output, r.output
    assert not list(tmp_path.iterdir())
