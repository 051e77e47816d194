"""CURVE key folders: one key pair per machine, and the public keys a graph lets in.

``egoseek keys generate DIR`` makes a folder that ``EGOSEEK_KEYS=DIR`` (or ``--keys DIR``)
names for every process of a tcp graph::

    DIR/                    mode 0700
      NAME.key              this machine's public key: give it to the other machines
      NAME.key_secret       its secret key, mode 0600: never copy it anywhere
      authorized/           the public keys allowed to join (this machine's own, the others')
        NAME.key
      hub.key               only where the hub runs elsewhere: that machine's public key

The files are pyzmq's own certificate format (``zmq.auth.create_certificates``). A process
serves with its secret key, accepts only peers whose public key is in ``authorized/``, and
connects to the hub with ``hub.key`` as the server's key (its own public key where it is
absent: the hub runs on this machine). docs/security.md has the set-up for a robot and a
workstation.
"""

from __future__ import annotations

import dataclasses
import hashlib
import os
import re
import shutil
import socket
import stat
from pathlib import Path

import zmq
import zmq.auth
from zmq.utils import z85

from .address import AddressError

AUTHORIZED = "authorized"
HUB_KEY = "hub.key"
_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]{0,63}$")


class KeysError(AddressError):
    """A key folder or key file that cannot be used; the message says how to fix it. (An
    AddressError: like a bad address, it stops a process before it joins the graph.)"""


@dataclasses.dataclass(frozen=True)
class Keys:
    """One process's CURVE material: its key pair, the keys it admits, the hub's key."""

    directory: Path
    name: str
    public: bytes  # z85, 40 bytes
    secret: bytes  # z85
    authorized: dict[bytes, str]  # z85 public key -> the file it came from (in authorized/)
    hub: bytes  # z85 public key of the hub this folder joins
    authorized_mtime: int = 0  # of authorized/ when it was read

    @property
    def fingerprint(self) -> str:
        return fingerprint(self.public)

    def is_authorized(self, public: bytes) -> bool:
        return public in self.authorized

    def authorized_version(self) -> int:
        """A number that changes whenever files are added to or removed from ``authorized/``
        (its modification time, read now)."""
        return _mtime(self.directory / AUTHORIZED)

    def refreshed(self) -> Keys:
        """These keys, with ``authorized/`` read again if files were added or removed since
        (a key authorized or revoked while the graph runs counts for new connections)."""
        mtime = self.authorized_version()
        if mtime == self.authorized_mtime:
            return self
        return dataclasses.replace(
            self, authorized=_read_authorized(self.directory), authorized_mtime=mtime
        )


def fingerprint(public: bytes | str) -> str:
    """A short, stable name for a public key (z85 text): 16 hex digits of its SHA-256."""
    raw = z85.decode(public.encode() if isinstance(public, str) else public)
    digest = hashlib.sha256(raw).hexdigest()[:16]
    return ":".join(digest[i : i + 4] for i in range(0, 16, 4))


def default_name() -> str:
    """This machine's short host name, usable as a key file name."""
    name = re.sub(r"[^A-Za-z0-9_.-]", "-", socket.gethostname().split(".")[0]) or "egoseek"
    return name if _NAME.match(name) else "egoseek"


def generate(directory: str | os.PathLike, name: str | None = None) -> Keys:
    """Write a new key pair into ``directory`` (made 0700) and authorize its public key."""
    directory = Path(directory).expanduser().absolute()
    name = name or default_name()
    if not _NAME.match(name) or name == "hub":
        raise KeysError(
            f"bad key name {name!r}: use letters, digits, '.', '-', '_' (not 'hub'), e.g. robot"
        )
    existing = sorted(directory.glob("*.key_secret")) if directory.is_dir() else []
    if existing:
        raise KeysError(
            f"{directory} already holds a key pair ({existing[0].name}); one folder holds one "
            f"machine's keys. Fix: use another folder, or delete {existing[0]} and its .key first"
        )
    old_umask = os.umask(0o077)  # the secret file is never readable by others, not even briefly
    try:
        directory.mkdir(parents=True, exist_ok=True, mode=0o700)
        (directory / AUTHORIZED).mkdir(exist_ok=True, mode=0o700)
        public_file, secret_file = zmq.auth.create_certificates(
            directory, name, metadata={"egoseek-name": name}
        )
    finally:
        os.umask(old_umask)
    os.chmod(directory, 0o700)
    os.chmod(secret_file, 0o600)
    os.chmod(public_file, 0o644)
    shutil.copyfile(public_file, directory / AUTHORIZED / Path(public_file).name)
    return load(directory)


def authorize(
    directory: str | os.PathLike, public_file: str | os.PathLike, hub: bool = False
) -> tuple[Path, str]:
    """Copy a public key file into ``directory/authorized/`` (and, with ``hub``, make it the
    hub's key); returns where it went and its fingerprint."""
    directory = Path(directory).expanduser().absolute()
    source = Path(public_file).expanduser()
    public = read_public_key(source)
    if not (directory / AUTHORIZED).is_dir():
        raise KeysError(
            f"{directory} is not a key folder (no {AUTHORIZED}/). Fix: `egoseek keys generate "
            f"{directory}` first"
        )
    name = source.name if source.name.endswith(".key") else f"{source.name}.key"
    if name == HUB_KEY:
        raise KeysError(
            f"{source} is named {HUB_KEY}; copy it under the machine's name (e.g. robot.key)"
        )
    target = directory / AUTHORIZED / name
    if target.exists() and read_public_key(target) != public:
        raise KeysError(
            f"{target} already holds another key ({fingerprint(read_public_key(target))}); "
            f"rename {source.name}, or delete {target} first"
        )
    if source.resolve() != target.resolve():
        shutil.copyfile(source, target)
        os.chmod(target, 0o644)
    if hub:
        shutil.copyfile(source, directory / HUB_KEY)
        os.chmod(directory / HUB_KEY, 0o644)
    return target, fingerprint(public)


def read_public_key(path: Path) -> bytes:
    """The z85 public key in a ``.key`` file; refuses a file that holds a secret key."""
    try:
        public, secret = zmq.auth.load_certificate(path)
    except (OSError, ValueError) as exc:
        raise KeysError(f"{path}: not a key file ({exc})") from None
    if secret:
        raise KeysError(
            f"{path} holds a secret key: give the public NAME.key, never the .key_secret"
        )
    _check_z85(public, path)
    return public


def load(directory: str | os.PathLike) -> Keys:
    """Read and check a key folder (see the module docstring); raises :class:`KeysError`."""
    directory = Path(directory).expanduser().absolute()
    if not directory.is_dir():
        raise KeysError(
            f"no key folder at {directory}. Fix: `egoseek keys generate {directory}` (then "
            "authorize the other machines' keys), or point EGOSEEK_KEYS / --keys at yours"
        )
    secrets = sorted(directory.glob("*.key_secret"))
    if len(secrets) != 1:
        found = ", ".join(p.name for p in secrets) or "none"
        raise KeysError(
            f"{directory} must hold exactly one secret key (NAME.key_secret), found {found}. "
            f"Fix: `egoseek keys generate DIR` makes one; keep one machine's pair per folder"
        )
    secret_file = secrets[0]
    _check_private(secret_file, f"chmod 600 {secret_file}")
    try:
        public, secret = zmq.auth.load_certificate(secret_file)
    except (OSError, ValueError) as exc:
        raise KeysError(f"{secret_file}: not a key file ({exc})") from None
    if not secret:
        raise KeysError(f"{secret_file} has no secret-key line; regenerate it")
    _check_z85(public, secret_file)
    _check_z85(secret, secret_file)
    if zmq.curve_public(secret) != public:
        raise KeysError(f"{secret_file}: its public and secret keys do not belong together")
    authorized = _read_authorized(directory)
    name = secret_file.name[: -len(".key_secret")]
    if public not in authorized:
        raise KeysError(
            f"this machine's own key ({name}.key) is not in {directory / AUTHORIZED}, so its "
            f"nodes could not reach each other. Fix: `egoseek keys authorize {directory} "
            f"{directory / (name + '.key')}`"
        )
    hub = public
    if (directory / HUB_KEY).exists():
        hub = read_public_key(directory / HUB_KEY)
        if hub not in authorized:
            raise KeysError(
                f"{directory / HUB_KEY} names a key that is not in {AUTHORIZED}/. Fix: `egoseek "
                f"keys authorize {directory} THE_HUB.key --hub`"
            )
    return Keys(directory, name, public, secret, authorized, hub, _mtime(directory / AUTHORIZED))


def _mtime(folder: Path) -> int:
    try:
        return folder.stat().st_mtime_ns
    except OSError:
        return 0


def _read_authorized(directory: Path) -> dict[bytes, str]:
    folder = directory / AUTHORIZED
    if not folder.is_dir():
        raise KeysError(
            f"no {AUTHORIZED}/ folder in {directory}. Fix: `egoseek keys generate DIR` makes one"
        )
    info = folder.stat()
    if info.st_uid not in (os.getuid(), 0) or info.st_mode & 0o022:
        raise KeysError(
            f"{folder} can be changed by other users (mode {stat.S_IMODE(info.st_mode):04o}, "
            f"owner uid {info.st_uid}), so anyone could admit a key. Fix: chmod 700 {folder} "
            "(and own it)"
        )
    keys: dict[bytes, str] = {}
    for path in sorted(folder.glob("*.key")):
        keys[read_public_key(path)] = path.name
    return keys


def _check_private(path: Path, fix: str) -> None:
    info = path.stat()
    if info.st_uid != os.getuid():
        raise KeysError(f"{path} belongs to uid {info.st_uid}, not to you (uid {os.getuid()})")
    if info.st_mode & 0o077:
        raise KeysError(
            f"{path} can be read by other users (mode {stat.S_IMODE(info.st_mode):04o}); a "
            f"secret key must be private. Fix: {fix}"
        )


def _check_z85(key: bytes, path: Path) -> None:
    try:
        ok = len(key) == 40 and len(z85.decode(key)) == 32
    except (ValueError, KeyError, IndexError):
        ok = False
    if not ok:
        raise KeysError(f"{path}: {key[:12]!r}... is not a 40-character z85 CURVE key")
