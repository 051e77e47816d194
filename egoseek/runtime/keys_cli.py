"""``egoseek keys generate|authorize|list``: the CURVE key folders of tcp graphs."""

from __future__ import annotations

import argparse
import json
import os
import sys
from typing import Any

EPILOG = """\
examples:
  egoseek keys generate ~/.egoseek/keys                 # this machine's key pair, named after the host
  egoseek keys generate ~/.egoseek/keys --name robot
  egoseek keys authorize ~/.egoseek/keys station.key    # let that machine's nodes in
  egoseek keys authorize ~/.egoseek/keys robot.key --hub  # ...and it runs the hub
  egoseek keys list ~/.egoseek/keys --json

A robot and a workstation (docs/security.md):
  robot$   egoseek keys generate ~/.egoseek/keys --name robot
  station$ egoseek keys generate ~/.egoseek/keys --name station
  (copy robot.key to the station and station.key to the robot: public keys only)
  robot$   egoseek keys authorize ~/.egoseek/keys station.key
  station$ egoseek keys authorize ~/.egoseek/keys robot.key --hub
  both$    export EGOSEEK_KEYS=~/.egoseek/keys EGOSEEK_HUB=tcp://ROBOT_IP:7400
"""


def register(commands: Any, bench: Any) -> None:
    keys = commands.add_parser(
        "keys",
        help="make and manage the CURVE keys of a tcp graph",
        description=(
            "A tcp graph admits only processes whose public key is in the key folder's "
            "authorized/ (EGOSEEK_KEYS=DIR or --keys DIR on every machine)."
        ),
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    verbs = keys.add_subparsers(dest="verb", metavar="VERB", required=True)

    p = _verb(
        verbs,
        "generate",
        "write this machine's key pair and an authorized/ folder holding its public key",
        "  egoseek keys generate ~/.egoseek/keys\n"
        "  egoseek keys generate /etc/egoseek/keys --name robot --json\n",
    )
    p.add_argument("directory", metavar="DIR", help="the key folder (made, mode 0700)")
    p.add_argument("--name", help="the key's name (default: this machine's host name)")
    p.set_defaults(func=_generate)

    p = _verb(
        verbs,
        "authorize",
        "admit another machine's public key (NAME.key) into DIR/authorized/",
        "  egoseek keys authorize ~/.egoseek/keys station.key\n"
        "  egoseek keys authorize ~/.egoseek/keys robot.key --hub   # robot runs the hub\n",
    )
    p.add_argument("directory", metavar="DIR", help="this machine's key folder")
    p.add_argument("public_keys", nargs="+", metavar="NAME.key", help="public key file(s)")
    p.add_argument(
        "--hub",
        action="store_true",
        help="that machine runs the hub: connect to it with this key (DIR/hub.key)",
    )
    p.set_defaults(func=_authorize)

    p = _verb(
        verbs,
        "list",
        "show a key folder: this machine's key, the hub's, the authorized ones (fingerprints)",
        "  egoseek keys list ~/.egoseek/keys\n  egoseek keys list --json   # $EGOSEEK_KEYS\n",
    )
    p.add_argument(
        "directory", nargs="?", metavar="DIR", help="the key folder (default: $EGOSEEK_KEYS)"
    )
    p.set_defaults(func=_list)


def _verb(verbs: Any, name: str, help_text: str, examples: str) -> argparse.ArgumentParser:
    parser = verbs.add_parser(
        name,
        help=help_text,
        description=help_text,
        epilog="examples:\n" + examples,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--json", action="store_true", help="print JSON")
    return parser


def _run(handler):
    def run(args: argparse.Namespace) -> int:
        from .keys import KeysError

        try:
            return handler(args)
        except KeysError as exc:
            print(f"error: {exc}", file=sys.stderr)
            return 2

    return run


def _summary(keys) -> dict[str, Any]:
    from .keys import HUB_KEY, fingerprint

    hub_file = keys.directory / HUB_KEY
    return {
        "directory": str(keys.directory),
        "name": keys.name,
        "public_key": keys.public.decode(),
        "fingerprint": keys.fingerprint,
        "public_file": str(keys.directory / f"{keys.name}.key"),
        "secret_file": str(keys.directory / f"{keys.name}.key_secret"),
        "hub": {
            "fingerprint": fingerprint(keys.hub),
            "file": str(hub_file) if hub_file.exists() else None,
            "name": keys.authorized.get(keys.hub, "").removesuffix(".key"),
        },
        "authorized": [
            {"file": file, "fingerprint": fingerprint(key), "self": key == keys.public}
            for key, file in sorted(keys.authorized.items(), key=lambda item: item[1])
        ],
    }


@_run
def _generate(args: argparse.Namespace) -> int:
    from .keys import generate

    keys = generate(args.directory, args.name)
    summary = _summary(keys)
    if args.json:
        print(json.dumps(summary))
        return 0
    folder = summary["directory"]
    print(
        f"wrote the key pair {keys.name!r} (fingerprint {keys.fingerprint}) in {folder}\n"
        f"  {summary['public_file']}  public: give it to the graph's other machines\n"
        f"  {summary['secret_file']}  secret (mode 0600): never copy it anywhere\n"
        f"  {folder}/authorized/{keys.name}.key  this machine admits its own nodes\n"
        "next:\n"
        f"  here, for each other machine:  egoseek keys authorize {folder} THEIR.key "
        "(add --hub for the machine that runs the hub)\n"
        f"  on each other machine:         egoseek keys authorize DIR {keys.name}.key\n"
        f"  then every process:            EGOSEEK_KEYS={folder} (or --keys {folder})"
    )
    return 0


@_run
def _authorize(args: argparse.Namespace) -> int:
    from .keys import KeysError, authorize, load

    if args.hub and len(args.public_keys) != 1:
        raise KeysError("--hub names the one machine that runs the hub: give one NAME.key")
    added = [authorize(args.directory, path, args.hub) for path in args.public_keys]
    keys = load(args.directory)
    if args.json:
        print(json.dumps(_summary(keys)))
        return 0
    for target, print_ in added:
        role = " (the hub: DIR/hub.key)" if args.hub else ""
        print(f"authorized {target.name} ({print_}){role} in {keys.directory}/authorized")
    print("new connections of the graph's processes here admit it at once (no restart)")
    return 0


@_run
def _list(args: argparse.Namespace) -> int:
    from .keys import KeysError, load
    from .security import KEYS_ENV

    directory = args.directory or os.environ.get(KEYS_ENV)
    if not directory:
        raise KeysError(f"name a key folder, or set {KEYS_ENV}")
    summary = _summary(load(directory))
    if args.json:
        print(json.dumps(summary))
        return 0
    hub = summary["hub"]
    hub_text = (
        f"{hub['name'] or '?'} ({hub['fingerprint']}, from {hub['file']})"
        if hub["file"]
        else f"this machine ({hub['fingerprint']}; no hub.key)"
    )
    print(f"key folder {summary['directory']}")
    print(f"this machine: {summary['name']} ({summary['fingerprint']})")
    print(f"hub: {hub_text}")
    print(f"authorized ({len(summary['authorized'])}):")
    for entry in summary["authorized"]:
        mark = "  (this machine)" if entry["self"] else ""
        print(f"  {entry['file']:<24} {entry['fingerprint']}{mark}")
    return 0
