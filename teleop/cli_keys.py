"""``fracture-teleop keys init DIR``: credentials for a rig (see docs/security.md).

Writes a certificate authority, a certificate per role (``master``,
``slave``, ``observer``, ``router``; common name = role) and the MAVLink
signing key ``rig.key`` into DIR, keys mode 0600. Refuses to overwrite.
Then give ``--keys DIR`` to every node (each uses its own role's files;
copy to each host only what its role needs, see docs/security.md).
"""

from __future__ import annotations

import argparse

HELP = "create the rig's credentials: a CA, TLS certificates per role and the MAVLink signing key"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest="action", required=True, metavar="ACTION")
    init = sub.add_parser("init", help="create DIR with ca.pem, <role>.pem/.key and rig.key (never overwrites)")
    init.add_argument("dir", metavar="DIR", help="folder to create the credentials in")
    init.add_argument("--hosts", default="", metavar="NAME,...",
                      help="host names / IP addresses the certificates are valid for, besides localhost and "
                           "127.0.0.1 (e.g. slave-pc,10.0.0.2)")
    init.add_argument("--days", type=int, default=825, metavar="N", help="certificate validity (default 825 days)")


def run(args: argparse.Namespace) -> int:
    from teleop.credentials import init_keys, parse_hosts
    from teleop.protocol.credentials import ROLES

    hosts = parse_hosts(args.hosts)
    keys = init_keys(args.dir, hosts, valid_days=args.days)
    print(f"wrote {keys.root}: ca.pem, ca.key, {', '.join(f'{r}.pem/.key' for r in ROLES)}, rig.key "
          f"(valid for localhost, 127.0.0.1{''.join(', ' + h for h in hosts)}; private keys mode 0600)")
    print("next: give --keys DIR to master, slave and sim-plant; keep ca.key offline (docs/security.md)")
    return 0
