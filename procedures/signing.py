"""Signed test records: Ed25519 signatures over a campaign directory, and their verification.

Signing a finished (or stopped) campaign directory ``DIR`` writes:

``DIR/as_run/procedure.toml``, ``DIR/as_run/isolator.toml``
    Copies of the procedure and isolator texts as run (the procedure's hash must equal the record's
    ``procedure_sha256``), so the evidence travels with the directory.
``DIR/signature.json``
    The manifest: format, algorithm, signer, signing time (UTC), the public key and its fingerprint, the
    sha256 of every file the verdict rests on (``record.json``, ``report.html``, ``analysis.json`` when
    present, the two texts, every recording listed by the record), a sha256 per top-level record field and
    per measurement (so a verifier names the measurement that changed), and the Ed25519 signature of the
    canonical JSON of everything else in the manifest (keys sorted, no spaces, ASCII).

Why this is not circular: the report shows who signed it, when, and the key's fingerprint, and the
report's bytes are covered by the signature.  Signer, time and fingerprint are all known *before* the
signature is made, so the signer block is written into the report first, the report is hashed with the
other files, and only then the manifest is signed.  The report never holds the signature itself (it lives
in ``signature.json``); editing the signer block, like any other byte of the report, makes the report's hash
differ and ``record verify`` names the report.

Private key files must be mode 0600 (:mod:`procedures.key_files`); keys are PEM (PKCS#8 private key,
SubjectPublicKeyInfo public key).  The fingerprint is ``SHA256:`` and the unpadded base64 of the SHA-256
of the raw 32-byte public key (the OpenSSH style).
"""

from __future__ import annotations

import base64
import datetime as dt
import hashlib
import html
import json
import re
import shutil
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from cryptography.exceptions import InvalidSignature
from cryptography.hazmat.primitives import serialization
from cryptography.hazmat.primitives.asymmetric.ed25519 import Ed25519PrivateKey, Ed25519PublicKey

from ident.errors import InputError
from procedures.key_files import read_private_file, write_private_file
from procedures.test_record import sha256_file

SIGNATURE_FILE = "signature.json"
FORMAT = "isobench-signature/1"
AS_RUN = "as_run"
PRIVATE_KEY_FILE = "isobench-signing.key"
PUBLIC_KEY_FILE = "isobench-signing.pub"
_BLOCK_START, _BLOCK_END = "<!-- isobench-signature -->", "<!-- /isobench-signature -->"
_BLOCK_RE = re.compile(re.escape(_BLOCK_START) + ".*?" + re.escape(_BLOCK_END) + "\n?", re.S)


# ------------------------------------------------------------------------------------------------ keys


def generate_key_pair(directory: str | Path) -> tuple[Path, Path]:
    """Write a new Ed25519 key pair into ``directory`` (private key mode 0600); returns (private, public)."""
    out = Path(directory)
    out.mkdir(parents=True, exist_ok=True)
    private = Ed25519PrivateKey.generate()
    pem = private.private_bytes(serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8,
                                serialization.NoEncryption())
    pub = private.public_key().public_bytes(serialization.Encoding.PEM,
                                            serialization.PublicFormat.SubjectPublicKeyInfo)
    pub_path = out / PUBLIC_KEY_FILE
    if pub_path.exists():
        raise InputError(f"{pub_path}: already exists (not overwriting a key)")
    priv_path = write_private_file(out / PRIVATE_KEY_FILE, pem)
    pub_path.write_bytes(pub)
    return priv_path, pub_path


def load_private_key(path: str | Path) -> Ed25519PrivateKey:
    """An Ed25519 private key from a PEM file that only its owner may read (one-line :class:`InputError`)."""
    data = read_private_file(path)
    try:
        key = serialization.load_pem_private_key(data, password=None)
    except (ValueError, TypeError) as exc:
        raise InputError(f"{path}: not an unencrypted PEM private key ({exc})") from None
    if not isinstance(key, Ed25519PrivateKey):
        raise InputError(f"{path}: not an Ed25519 private key")
    return key


def load_public_key(path: str | Path) -> Ed25519PublicKey:
    """An Ed25519 public key from a PEM file (one-line :class:`InputError`)."""
    p = Path(path)
    try:
        data = p.read_bytes()
    except OSError as exc:
        raise InputError(f"{p}: cannot read public key ({exc.strerror})") from None
    try:
        key = serialization.load_pem_public_key(data)
    except (ValueError, TypeError) as exc:
        raise InputError(f"{p}: not a PEM public key ({exc})") from None
    if not isinstance(key, Ed25519PublicKey):
        raise InputError(f"{p}: not an Ed25519 public key")
    return key


def _raw(key: Ed25519PublicKey) -> bytes:
    return key.public_bytes(serialization.Encoding.Raw, serialization.PublicFormat.Raw)


def fingerprint(key: Ed25519PublicKey) -> str:
    """``SHA256:<unpadded base64>`` of the raw public key."""
    return "SHA256:" + base64.b64encode(hashlib.sha256(_raw(key)).digest()).decode("ascii").rstrip("=")


# ------------------------------------------------------------------------------------------------ manifest


def _canonical(obj: Any) -> bytes:
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), ensure_ascii=True).encode("ascii")


def _hash_json(obj: Any) -> str:
    return hashlib.sha256(_canonical(obj)).hexdigest()


def _measurement_keys(measurements: list[Any]) -> list[str]:
    """A name per measurement (``name``, or ``name [i]`` when a name repeats or is missing)."""
    names = [m.get("name") if isinstance(m, dict) else None for m in measurements]
    out: list[str] = []
    for i, n in enumerate(names):
        unique = isinstance(n, str) and names.count(n) == 1
        out.append(str(n) if unique else f"{n if isinstance(n, str) else 'measurement'} [{i}]")
    return out


def _record_hashes(record: dict[str, Any]) -> tuple[dict[str, str], dict[str, str]]:
    """(per top-level field except measurements, per measurement) sha256 of the canonical JSON."""
    fields = {k: _hash_json(v) for k, v in record.items() if k != "measurements"}
    ms = record.get("measurements", [])
    ms = ms if isinstance(ms, list) else []
    return fields, {k: _hash_json(m) for k, m in zip(_measurement_keys(ms), ms, strict=True)}


@dataclass(frozen=True)
class Signer:
    """Who signs, when, with which key (all known before the signature is made)."""

    name: str
    signed_utc: str
    key_fingerprint: str


def signer_block(signer: Signer) -> str:
    """The HTML the report shows about its signature."""
    return (f"{_BLOCK_START}\n<section id=\"signature\"><h2>Signature</h2><dl class=\"meta\">"
            f"<dt>signed by</dt><dd id=\"signer\">{html.escape(signer.name)}</dd>"
            f"<dt>signed (UTC)</dt><dd id=\"signed-utc\">{html.escape(signer.signed_utc)}</dd>"
            f"<dt>key fingerprint</dt><dd><code id=\"key-fingerprint\">{html.escape(signer.key_fingerprint)}"
            "</code></dd>"
            f"<dt>algorithm</dt><dd>Ed25519 over record.json, this report, the procedure and isolator texts as "
            f"run and every recording's sha256 ({SIGNATURE_FILE})</dd></dl>"
            "<p>Check with <code>isobench record verify DIR --public-key KEY.pub</code>.</p></section>\n"
            f"{_BLOCK_END}\n")


def _put_signer_block(report: Path, signer: Signer) -> None:
    text = _BLOCK_RE.sub("", report.read_text(encoding="utf-8"))
    block = signer_block(signer)
    at = text.rfind("</body>")
    text = text[:at] + block + text[at:] if at >= 0 else text + block
    report.write_text(text, encoding="utf-8")


def _now() -> str:
    return dt.datetime.now(dt.UTC).strftime("%Y-%m-%dT%H:%M:%SZ")


def _read_json(path: Path) -> Any:
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:
        raise InputError(f"{path}: unreadable ({exc})") from None


def sign_campaign(directory: str | Path, key_path: str | Path, signer: str | None = None) -> dict[str, Any]:
    """Sign a campaign directory that holds ``record.json`` and ``report.html``; returns the manifest.

    Parameters
    ----------
    directory
        The campaign directory.
    key_path
        Ed25519 private key (PEM, mode 0600).
    signer
        Name shown as the signer (default: the record's operator).
    """
    from procedures.procedure_file import load_procedure

    out = Path(directory)
    key = load_private_key(key_path)
    public = key.public_key()
    record_path, report_path = out / "record.json", out / "report.html"
    for p in (record_path, report_path):
        if not p.is_file():
            raise InputError(f"{out}: nothing to sign (no {p.name})")
    record = _read_json(record_path)
    state = _read_json(out / "campaign.json") if (out / "campaign.json").is_file() else {}
    variant = state.get("settings", {}).get("variant")
    try:
        proc_path = Path(record["procedure"])
        proc_sha = str(record["procedure_sha256"])
        recordings = [(str(r["path"]), str(r["sha256"])) for r in record.get("recordings", [])]
    except (KeyError, TypeError, AttributeError) as exc:
        raise InputError(f"{record_path}: not a test record ({exc})") from None
    proc = load_procedure(proc_path, variant)
    if proc.sha256 != proc_sha:
        raise InputError(f"{proc_path}: the procedure file changed since the campaign ran; not signing")
    for rel, sha in recordings:
        if sha256_file(out / rel) != sha:
            raise InputError(f"{out / rel}: recording differs from the hash in the record; not signing")
    as_run = out / AS_RUN
    as_run.mkdir(exist_ok=True)
    shutil.copyfile(proc_path, as_run / "procedure.toml")
    shutil.copyfile(proc.isolator, as_run / "isolator.toml")
    who = Signer(name=signer or str(record.get("operator", "unknown")), signed_utc=_now(),
                 key_fingerprint=fingerprint(public))
    _put_signer_block(report_path, who)
    items = [("record", "record.json"), ("report", "report.html")]
    if (out / "analysis.json").is_file():
        items.append(("analysis", "analysis.json"))
    items += [("procedure", f"{AS_RUN}/procedure.toml"), ("isolator", f"{AS_RUN}/isolator.toml")]
    items += [("recording", rel) for rel, _ in recordings]
    fields, measurements = _record_hashes(record)
    manifest: dict[str, Any] = {
        "format": FORMAT, "algorithm": "Ed25519", "signer": who.name, "signed_utc": who.signed_utc,
        "key_fingerprint": who.key_fingerprint, "public_key": base64.b64encode(_raw(public)).decode("ascii"),
        "files": [{"item": kind, "path": path, "sha256": sha256_file(out / path)} for kind, path in items],
        "record_fields": fields, "measurements": measurements,
        "originals": {"procedure": str(proc_path.resolve()), "isolator": str(Path(proc.isolator).resolve())},
    }
    manifest["signature"] = base64.b64encode(key.sign(_canonical(manifest))).decode("ascii")
    tmp = out / (SIGNATURE_FILE + ".tmp")
    tmp.write_text(json.dumps(manifest, indent=2), encoding="utf-8")
    tmp.replace(out / SIGNATURE_FILE)
    return manifest


# ------------------------------------------------------------------------------------------------ verify


@dataclass(frozen=True)
class Problem:
    """One thing that changed: ``item`` is signature, record, measurement, report, analysis, procedure,
    isolator or recording; ``name`` which one (a measurement name, a file path)."""

    item: str
    name: str
    message: str

    def to_json(self) -> dict[str, str]:
        """``{"item", "name", "message"}``."""
        return {"item": self.item, "name": self.name, "message": self.message}

    def __str__(self) -> str:
        return f"{self.item} {self.name}: {self.message}" if self.name else f"{self.item}: {self.message}"


@dataclass(frozen=True)
class Verification:
    """Outcome of :func:`verify_campaign`.

    Attributes
    ----------
    directory : str
    signer, signed_utc, key_fingerprint : str
        As the manifest states them ("" when it is unreadable).
    public_key_fingerprint : str
        Fingerprint of the public key checked against.
    files_checked : int
        Files the manifest lists.
    problems : tuple of Problem
        Every change found; empty when intact.
    """

    directory: str
    signer: str
    signed_utc: str
    key_fingerprint: str
    public_key_fingerprint: str
    files_checked: int
    problems: tuple[Problem, ...] = field(default=())

    @property
    def intact(self) -> bool:
        """Nothing changed and the signature is ours."""
        return not self.problems

    def to_json(self) -> dict[str, Any]:
        """Plain dict for ``record verify --json``."""
        return {"directory": self.directory, "intact": self.intact, "signer": self.signer,
                "signed_utc": self.signed_utc, "key_fingerprint": self.key_fingerprint,
                "public_key_fingerprint": self.public_key_fingerprint, "files_checked": self.files_checked,
                "problems": [p.to_json() for p in self.problems]}


def _check_signature(manifest: dict[str, Any], public: Ed25519PublicKey) -> list[Problem]:
    mine = fingerprint(public)
    theirs = manifest.get("key_fingerprint")
    if theirs != mine:
        return [Problem("signature", "", f"signed with another key (fingerprint {theirs}), not with this public "
                                         f"key ({mine})")]
    body = {k: v for k, v in manifest.items() if k != "signature"}
    try:
        public.verify(base64.b64decode(str(manifest.get("signature", "")), validate=True), _canonical(body))
    except (InvalidSignature, ValueError):
        return [Problem("signature", "", f"does not verify with this public key: {SIGNATURE_FILE} was edited "
                                         "or the signature was not made with this key")]
    return []


def _record_problems(out: Path, manifest: dict[str, Any]) -> list[Problem]:
    """Name what changed inside ``record.json`` (called when its hash differs)."""
    try:
        record = json.loads((out / "record.json").read_text(encoding="utf-8"))
        if not isinstance(record, dict):
            raise ValueError("not a JSON object")
    except (OSError, ValueError) as exc:
        return [Problem("record", "record.json", f"changed and unreadable ({exc})")]
    fields, measurements = _record_hashes(record)
    was_f, was_m = manifest.get("record_fields", {}), manifest.get("measurements", {})
    problems = [Problem("measurement", n, "changed since signing" if n in measurements else "removed")
                for n, h in was_m.items() if measurements.get(n) != h]
    problems += [Problem("measurement", n, "added after signing") for n in measurements if n not in was_m]
    problems += [Problem("record", f, "field changed since signing" if f in fields else "field removed")
                 for f, h in was_f.items() if fields.get(f) != h]
    problems += [Problem("record", f, "field added after signing") for f in fields if f not in was_f]
    return problems or [Problem("record", "record.json", "bytes changed since signing (same content)")]


def _original_problems(manifest: dict[str, Any], files: list[tuple[str, str, str]]) -> list[Problem]:
    """The procedure / isolator files the record names, where they still exist, against the signed texts."""
    signed = {item: sha for item, _, sha in files if item in ("procedure", "isolator")}
    originals = manifest.get("originals", {})
    problems = []
    for item, sha in signed.items():
        original = Path(str(originals.get(item, "")))
        if originals.get(item) and original.is_file() and sha256_file(original) != sha:
            problems.append(Problem(item, str(original), "the file the record names changed since signing "
                                                         f"(the signed copy is in {AS_RUN}/)"))
    return problems


def verify_campaign(directory: str | Path, public_key: str | Path) -> Verification:
    """Recompute every hash of a signed campaign directory from disk and check the signature.

    Raises
    ------
    InputError
        When the directory is not signed or the public key cannot be read (exit 2, not a verdict).
    """
    out = Path(directory)
    public = load_public_key(public_key)
    path = out / SIGNATURE_FILE
    if not out.is_dir():
        raise InputError(f"{out}: no such campaign directory")
    if not path.is_file():
        raise InputError(f"{out}: not signed (no {SIGNATURE_FILE})")
    try:
        manifest = json.loads(path.read_text(encoding="utf-8"))
        if not isinstance(manifest, dict) or manifest.get("format") != FORMAT:
            raise ValueError(f"not an {FORMAT} manifest")
        files = [(str(f["item"]), str(f["path"]), str(f["sha256"])) for f in manifest["files"]]
    except (OSError, ValueError, KeyError, TypeError) as exc:
        return Verification(str(out), "", "", "", fingerprint(public), 0,
                            (Problem("signature", SIGNATURE_FILE, f"unreadable ({exc})"),))
    problems = _check_signature(manifest, public)
    for item, rel, sha in files:
        p = out / rel
        if Path(rel).is_absolute() or ".." in Path(rel).parts:
            problems.append(Problem("signature", rel, "names a file outside the directory"))
            continue
        if not p.is_file():
            problems.append(Problem(item, rel, "missing"))
            continue
        if sha256_file(p) == sha:
            continue
        if item == "record":
            problems += _record_problems(out, manifest)
        else:
            problems.append(Problem(item, rel, "changed since signing (sha256 differs)"))
    problems += _original_problems(manifest, files)
    return Verification(str(out), str(manifest.get("signer", "")), str(manifest.get("signed_utc", "")),
                        str(manifest.get("key_fingerprint", "")), fingerprint(public), len(files), tuple(problems))
