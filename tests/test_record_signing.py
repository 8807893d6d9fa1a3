"""Signed test records: keys, a signed campaign, tamper tests, another key, refused key files."""

from __future__ import annotations

import json
import os
import re
import shutil
from pathlib import Path

import pytest

from procedures.cli import main
from procedures.signing import SIGNATURE_FILE, sign_campaign, verify_campaign

ROOT = Path(__file__).resolve().parent.parent
PAPER_PROCEDURE = ROOT / "procedures" / "paper_acceptance.toml"
SIM_BENCH = ROOT / "procedures" / "benches" / "sim.toml"
SIGNER = "Q. Engineer"

pytestmark = pytest.mark.slow


def run(capsys: pytest.CaptureFixture[str], *argv: object) -> tuple[int, str, str]:
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


def _keys(directory: Path) -> tuple[Path, Path]:
    assert main(["keys", "new", "--out", str(directory)]) == 0
    return directory / "isobench-signing.key", directory / "isobench-signing.pub"


@pytest.fixture(scope="session")
def signed(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """One real campaign (six quick sweeps on the simulated bench), signed through the bench's [signing]."""
    d = tmp_path_factory.mktemp("signed")
    private, public = _keys(d / "keys")
    other_private, other_public = _keys(d / "other-keys")
    bench = d / "bench.toml"
    bench.write_text(SIM_BENCH.read_text() + f'\n[signing]\nkey = "keys/{private.name}"\nsigner = "{SIGNER}"\n')
    # the demo's procedure with 6 oct/min sweeps (the cheapest that identifies all six modes)
    text = PAPER_PROCEDURE.read_text()
    text = text.replace("rate_oct_per_min = 2.0", "rate_oct_per_min = 6.0")
    text = text.replace('"isolators/paper.toml"', f'"{ROOT}/procedures/isolators/paper.toml"')
    text = text.replace('"benches/sim.toml"', f'"{bench}"')
    procedure = d / "quick.toml"
    procedure.write_text(text)
    out = d / "campaign"
    code = main(["campaign", "run", str(procedure), "--sim", "--serial", "T-SIGN", "--operator", "pytest",
                 "-o", str(out), "--quiet"])
    assert code == 0
    return {"dir": out, "private": private, "public": public, "other_private": other_private,
            "other_public": other_public, "procedure": procedure, "bench": bench}


@pytest.fixture
def copy(signed: dict[str, Path], tmp_path: Path) -> Path:
    """A private copy of the signed campaign directory for one test to tamper with."""
    dst = tmp_path / "campaign"
    shutil.copytree(signed["dir"], dst)
    return dst


def _verify(capsys: pytest.CaptureFixture[str], directory: Path, public: Path) -> tuple[int, dict]:
    code, out, _ = run(capsys, "record", "verify", directory, "--public-key", public, "--json")
    return code, json.loads(out)


def test_untouched_signed_campaign_verifies(capsys: pytest.CaptureFixture[str], signed: dict[str, Path]) -> None:
    out = signed["dir"]
    code, res = _verify(capsys, out, signed["public"])
    assert code == 0 and res["intact"] and res["problems"] == []
    manifest = json.loads((out / SIGNATURE_FILE).read_text())
    files = {f["path"] for f in manifest["files"]}
    assert {"record.json", "report.html", "analysis.json", "as_run/procedure.toml", "as_run/isolator.toml"} <= files
    assert {f"runs/{axis}.mcap" for axis in ("Tx", "Ty", "Tz", "Rx", "Ry", "Rz")} <= files
    assert res["files_checked"] == len(files) == 11
    assert res["signer"] == SIGNER and res["key_fingerprint"] == res["public_key_fingerprint"]
    assert res["key_fingerprint"].startswith("SHA256:")
    # the report shows who signed it, when, and the key's fingerprint
    report = (out / "report.html").read_text()
    assert f'<dd id="signer">{SIGNER}</dd>' in report
    assert f'<dd id="signed-utc">{res["signed_utc"]}</dd>' in report
    assert res["key_fingerprint"] in report
    assert (out / "as_run" / "procedure.toml").read_bytes() == signed["procedure"].read_bytes()
    code, text, _ = run(capsys, "record", "verify", out, "--public-key", signed["public"])
    assert code == 0 and "intact" in text and SIGNER in text


def test_one_digit_of_one_measurement(capsys: pytest.CaptureFixture[str], signed: dict[str, Path],
                                      copy: Path) -> None:
    path = copy / "record.json"
    text = path.read_text()
    m = json.loads(text)["measurements"][3]
    at = text.index(f'"name": "{m["name"]}"')
    value = re.compile(r'"value": -?\d').search(text, at)
    assert value is not None
    i = value.end() - 1
    path.write_text(text[:i] + str((int(text[i]) + 1) % 10) + text[i + 1:])
    code, res = _verify(capsys, copy, signed["public"])
    assert code == 1 and not res["intact"]
    assert [(p["item"], p["name"]) for p in res["problems"]] == [("measurement", m["name"])]
    code, text_out, _ = run(capsys, "record", "verify", copy, "--public-key", signed["public"])
    assert code == 1 and f"measurement {m['name']}" in text_out


def test_one_byte_of_one_recording(capsys: pytest.CaptureFixture[str], signed: dict[str, Path], copy: Path) -> None:
    path = copy / "runs" / "Ty.mcap"
    data = bytearray(path.read_bytes())
    data[len(data) // 2] ^= 0x01
    path.write_bytes(bytes(data))
    code, res = _verify(capsys, copy, signed["public"])
    assert code == 1
    assert [(p["item"], p["name"]) for p in res["problems"]] == [("recording", "runs/Ty.mcap")]


def test_one_character_of_the_procedure(capsys: pytest.CaptureFixture[str], signed: dict[str, Path],
                                        copy: Path) -> None:
    path = copy / "as_run" / "procedure.toml"
    text = path.read_text()
    path.write_text(text.replace("frequency_tolerance = 0.05", "frequency_tolerance = 0.06", 1))
    assert path.read_text() != text
    code, res = _verify(capsys, copy, signed["public"])
    assert code == 1
    assert [(p["item"], p["name"]) for p in res["problems"]] == [("procedure", "as_run/procedure.toml")]


def test_the_original_procedure_file_is_compared_too(capsys: pytest.CaptureFixture[str],
                                                     signed: dict[str, Path], copy: Path) -> None:
    original = signed["procedure"]
    text = original.read_text()
    try:
        original.write_text(text.replace("mac_min = 0.9", "mac_min = 0.8", 1))
        code, res = _verify(capsys, copy, signed["public"])
    finally:
        original.write_text(text)
    assert code == 1
    assert [(p["item"], p["name"]) for p in res["problems"]] == [("procedure", str(original.resolve()))]
    assert _verify(capsys, copy, signed["public"])[0] == 0


def test_one_character_of_the_report(capsys: pytest.CaptureFixture[str], signed: dict[str, Path], copy: Path) -> None:
    path = copy / "report.html"
    text = path.read_text()
    assert 'id="verdict">PASS<' in text
    path.write_text(text.replace('id="verdict">PASS<', 'id="verdict">PASs<', 1))
    code, res = _verify(capsys, copy, signed["public"])
    assert code == 1
    assert [(p["item"], p["name"]) for p in res["problems"]] == [("report", "report.html")]


def test_several_changes_are_each_named(capsys: pytest.CaptureFixture[str], signed: dict[str, Path],
                                        copy: Path) -> None:
    (copy / "runs" / "Rz.mcap").unlink()
    rec = json.loads((copy / "record.json").read_text())
    rec["verdict"] = "FAIL"
    (copy / "record.json").write_text(json.dumps(rec, indent=2))
    iso = copy / "as_run" / "isolator.toml"
    iso.write_text(iso.read_text() + "\n")
    code, res = _verify(capsys, copy, signed["public"])
    assert code == 1
    assert {(p["item"], p["name"]) for p in res["problems"]} == {
        ("record", "verdict"), ("recording", "runs/Rz.mcap"), ("isolator", "as_run/isolator.toml")}


def test_an_edited_signature_file_is_named(capsys: pytest.CaptureFixture[str], signed: dict[str, Path],
                                           copy: Path) -> None:
    path = copy / SIGNATURE_FILE
    manifest = json.loads(path.read_text())
    manifest["signer"] = "Somebody Else"
    path.write_text(json.dumps(manifest))
    code, res = _verify(capsys, copy, signed["public"])
    assert code == 1
    assert [p["item"] for p in res["problems"]] == ["signature"]
    assert "does not verify" in res["problems"][0]["message"]


def test_another_key_fails_saying_so(capsys: pytest.CaptureFixture[str], signed: dict[str, Path], copy: Path) -> None:
    code, res = _verify(capsys, signed["dir"], signed["other_public"])
    assert code == 1 and [p["item"] for p in res["problems"]] == ["signature"]
    assert "another key" in res["problems"][0]["message"]
    # signed with the other key: the first key's holder is told it was another key
    sign_campaign(copy, signed["other_private"], "Mallory")
    code, res = _verify(capsys, copy, signed["public"])
    assert code == 1 and "another key" in res["problems"][0]["message"]
    assert verify_campaign(copy, signed["other_public"]).intact
    # and a manifest whose fingerprint was changed to ours still fails: the signature is not ours
    path = copy / SIGNATURE_FILE
    manifest = json.loads(path.read_text())
    manifest["key_fingerprint"] = verify_campaign(signed["dir"], signed["public"]).key_fingerprint
    path.write_text(json.dumps(manifest))
    code, res = _verify(capsys, copy, signed["public"])
    assert code == 1 and "does not verify" in res["problems"][0]["message"]


def test_resume_signs_with_sign_key(capsys: pytest.CaptureFixture[str], signed: dict[str, Path], copy: Path) -> None:
    code, out, _ = run(capsys, "campaign", "resume", copy, "--quiet", "--sign-key", signed["other_private"],
                       "--signer", "R. Esume")
    assert code == 0 and "signed by R. Esume" in out
    assert verify_campaign(copy, signed["other_public"]).intact
    res = verify_campaign(copy, signed["public"])
    assert not res.intact and res.signer == "R. Esume"


def test_keys_are_private_and_open_keys_are_refused(capsys: pytest.CaptureFixture[str], signed: dict[str, Path],
                                                    tmp_path: Path) -> None:
    assert (signed["private"].stat().st_mode & 0o777) == 0o600
    open_key = tmp_path / "open.key"
    shutil.copyfile(signed["private"], open_key)
    os.chmod(open_key, 0o644)
    code, out, err = run(capsys, "campaign", "resume", signed["dir"], "--sign-key", open_key)
    assert code == 2 and out == ""
    assert len(err.strip().splitlines()) == 1 and "open to other users" in err and "chmod 600" in err
    code, _, err = run(capsys, "campaign", "run", signed["procedure"], "--sim", "-o", tmp_path / "never",
                       "--sign-key", open_key)
    assert code == 2 and "open to other users" in err and not (tmp_path / "never").exists()
    code, _, err = run(capsys, "keys", "new", "--out", signed["private"].parent)
    assert code == 2 and "already exists" in err


def test_verify_bad_input_is_exit_2(capsys: pytest.CaptureFixture[str], signed: dict[str, Path],
                                    tmp_path: Path) -> None:
    code, _, err = run(capsys, "record", "verify", tmp_path, "--public-key", signed["public"])
    assert code == 2 and "not signed" in err
    code, _, err = run(capsys, "record", "verify", signed["dir"], "--public-key", signed["private"])
    assert code == 2 and "public key" in err


def test_bench_signing_table_rejects_unknown_keys(tmp_path: Path) -> None:
    from bench.config import load_bench_config
    from ident.errors import InputError

    bench = tmp_path / "bench.toml"
    bench.write_text(SIM_BENCH.read_text() + '\n[signing]\nkey = "k.pem"\nsinger = "typo"\n')
    with pytest.raises(InputError, match="signing.singer: unknown field"):
        load_bench_config(bench)
    bench.write_text(SIM_BENCH.read_text() + '\n[signing]\nkey = "k.pem"\n')
    cfg = load_bench_config(bench)
    assert cfg.signing is not None and cfg.signing.key == tmp_path / "k.pem" and cfg.signing.signer == ""
    assert load_bench_config(SIM_BENCH).signing is None
