"""The layout of a rig's credentials directory (``fracture-teleop keys init DIR``).

Every node agrees on these file names: the master, slave, observer and router
find their certificate by role, the slave and the rig find the MAVLink signing
key. Only paths and a check that a role's files are there; writing the keys is
:mod:`teleop.credentials` (it needs ``cryptography``), using them is
:mod:`teleop.link.security`. See docs/security.md.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from teleop.core.errors import UserError

#: The roles a certificate can carry (its common name).
ROLES = ("master", "slave", "observer", "router")
CA_CERT = "ca.pem"
CA_KEY = "ca.key"
RIG_KEY = "rig.key"


@dataclass(frozen=True, slots=True)
class KeysDir:
    """Paths inside a credentials directory (nothing is read until asked)."""

    root: Path

    @property
    def ca_cert(self) -> Path:
        return self.root / CA_CERT

    @property
    def ca_key(self) -> Path:
        return self.root / CA_KEY

    @property
    def rig_key(self) -> Path:
        return self.root / RIG_KEY

    def cert(self, role: str) -> Path:
        _check_role(role)
        return self.root / f"{role}.pem"

    def key(self, role: str) -> Path:
        _check_role(role)
        return self.root / f"{role}.key"

    def all_files(self) -> list[Path]:
        files = [self.ca_cert, self.ca_key, self.rig_key]
        for role in ROLES:
            files += [self.cert(role), self.key(role)]
        return files

    def require(self, role: str) -> None:
        """Check that a node of ``role`` finds what it needs; one-line :class:`UserError` if not."""
        if not self.root.is_dir():
            raise UserError(f"--keys {self.root}: no such directory (create one with: fracture-teleop keys init DIR)")
        for path in (self.ca_cert, self.cert(role), self.key(role)):
            if not path.is_file():
                raise UserError(
                    f"--keys {self.root}: {path.name} missing (a {role} needs ca.pem, {role}.pem, {role}.key)"
                )
        mode = self.key(role).stat().st_mode & 0o777
        if mode & 0o077:
            raise UserError(
                f"--keys {self.root}: {self.key(role).name} has mode {mode:04o}, others can read it; "
                f"run: chmod 600 {self.key(role)}"
            )


def _check_role(role: str) -> None:
    if role not in ROLES:
        raise UserError(f"role {role!r}: expected one of {', '.join(ROLES)}")
