"""``isobench keys new`` and ``isobench record verify``: signing keys and signed test records.

``record verify DIR --public-key FILE [--json]`` exits 0 when every signed item is intact, 1 when anything
changed (each item named), 2 for bad input (no signature, unreadable key).  Campaign commands sign through
:func:`sign_after_campaign`.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

EXIT_OK, EXIT_FAIL = 0, 1


def register(sub: argparse._SubParsersAction) -> None:
    """Add ``keys``."""
    keys = sub.add_parser("keys", help="Ed25519 keys that sign test records")
    ksub = keys.add_subparsers(dest="keys_command", required=True)
    new = ksub.add_parser("new", help="write a new key pair (private key mode 0600)")
    new.add_argument("--out", type=Path, required=True, metavar="DIR", help="directory for the two key files")
    new.set_defaults(func=cmd_keys_new)


def register_verify(rsub: argparse._SubParsersAction) -> None:
    """Add ``record verify`` to the ``record`` sub-commands."""
    ver = rsub.add_parser("verify", help="check a signed campaign directory: exit 0 intact, 1 changed")
    ver.add_argument("directory", type=Path, metavar="DIR")
    ver.add_argument("--public-key", type=Path, required=True, metavar="FILE", help="the signer's public key (PEM)")
    ver.add_argument("--json", action="store_true", help="print the result as JSON")
    ver.set_defaults(func=cmd_verify)


def add_sign_options(parser: argparse.ArgumentParser) -> None:
    """``--sign-key`` and ``--signer`` of ``campaign run`` / ``campaign resume``."""
    parser.add_argument("--sign-key", type=Path, metavar="FILE",
                        help="sign the record with this Ed25519 private key (default: the bench file's [signing])")
    parser.add_argument("--signer", metavar="NAME", help="name shown as the signer (default: [signing] signer, "
                                                         "else the operator)")


def cmd_keys_new(args: argparse.Namespace) -> int:
    """``isobench keys new``."""
    from procedures.signing import fingerprint, generate_key_pair, load_public_key

    private, public = generate_key_pair(args.out)
    print(json.dumps({"private_key": str(private), "public_key": str(public),
                      "fingerprint": fingerprint(load_public_key(public))}))
    return EXIT_OK


def cmd_verify(args: argparse.Namespace) -> int:
    """``isobench record verify``."""
    from procedures.signing import verify_campaign

    result = verify_campaign(args.directory, args.public_key)
    if args.json:
        print(json.dumps(result.to_json(), indent=2))
    elif result.intact:
        print(f"{result.directory}: intact ({result.files_checked} files); signed by {result.signer} on "
              f"{result.signed_utc}, key {result.key_fingerprint}")
    else:
        print(f"{result.directory}: NOT INTACT ({len(result.problems)} problem(s)); signed by "
              f"{result.signer or '?'} on {result.signed_utc or '?'}, key {result.key_fingerprint or '?'}")
        for p in result.problems:
            print(f"  {p}")
    return EXIT_OK if result.intact else EXIT_FAIL


def check_sign_key(key: Path | None) -> None:
    """Refuse a ``--sign-key`` that cannot be used (unreadable, open to others, not Ed25519): exit 2."""
    if key is not None:
        from procedures.signing import load_private_key

        load_private_key(key)


def plan_signing(directory: Path, key: Path | None, signer: str | None) -> tuple[Path, str | None] | None:
    """The key and signer name a campaign directory will be signed with, checked now (bad key: exit 2).

    ``--sign-key`` wins over the bench file's ``[signing]`` table; None when neither names a key.
    """
    from bench.config import load_bench_config
    from procedures.campaign import STATE_FILE
    from procedures.signing import load_private_key

    bench_signing = None
    state_path = directory / STATE_FILE
    if state_path.is_file():
        bench_signing = load_bench_config(json.loads(state_path.read_text())["settings"]["bench"]).signing
    key_path = key if key is not None else (bench_signing.key if bench_signing is not None else None)
    name = signer or (bench_signing.signer if bench_signing is not None and bench_signing.signer else None)
    if key_path is None:
        return None
    load_private_key(key_path)
    return key_path, name


def warn_stale_signature(directory: Path, hint: str) -> None:
    """Warn that ``DIR/signature.json`` (if any) signs files that were just rewritten."""
    from procedures.signing import SIGNATURE_FILE

    if (directory / SIGNATURE_FILE).is_file():
        print(f"isobench: warning: {directory / SIGNATURE_FILE} signs the files as they were before and no "
              f"longer matches ({hint})", file=sys.stderr)


def sign_after_campaign(directory: Path, plan: tuple[Path, str | None] | None) -> None:
    """Sign the campaign directory as planned by :func:`plan_signing`.

    Without a plan, an earlier ``signature.json`` no longer matches the rewritten record: say so.
    """
    from procedures.signing import SIGNATURE_FILE, sign_campaign

    if plan is None:
        warn_stale_signature(directory, "give --sign-key to sign again")
        return
    manifest = sign_campaign(directory, plan[0], plan[1])
    print(f"signed by {manifest['signer']} ({manifest['key_fingerprint']}): {directory / SIGNATURE_FILE}")
