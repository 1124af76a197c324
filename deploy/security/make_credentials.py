"""Generate the credentials and Zenoh configs of a secured multi-host deployment.

    python -m deploy.security.make_credentials --out secure/ --robots 8 --auth tls \
        --router-host 10.0.0.1 --router-port 7447

writes `router.json5` (listens, authenticates, enforces `acl.build_acl`), one client config per
role (`world.json5`, `learner.json5`, `recorder.json5`, `agent-<robot>.json5`) and either a
user/password dictionary (`--auth usrpwd`) or a private CA with one certificate per identity,
the common name being the identity (`--auth tls`: mutual TLS, encrypted links; needs `openssl`).
Copy the router's files to the router host and each client file (with its key) to its host; paths
inside the configs are absolute, set with `--install-dir` when the files will live elsewhere.
Secrets are written mode 0600; regenerate to rotate them.
"""

from __future__ import annotations

import argparse
import json
import os
import secrets
import shutil
import subprocess
import sys
from pathlib import Path

from deploy.security.acl import Deployment, build_acl

MAX_MESSAGE_BYTES = 16 * 1024 * 1024


def _merge(base: dict, extra: dict) -> dict:
    for k, v in extra.items():
        base[k] = _merge(base.get(k, {}), v) if isinstance(v, dict) and isinstance(base.get(k), dict) else v
    return base


def _write_private(path: Path, text: str) -> None:
    path.write_text(text)
    os.chmod(path, 0o600)


def _openssl(*argv: str) -> None:
    if shutil.which("openssl") is None:
        raise SystemExit("make_credentials: error: `openssl` not found; install it or use --auth usrpwd")
    proc = subprocess.run(["openssl", *argv], capture_output=True, text=True)
    if proc.returncode != 0:
        raise SystemExit(f"make_credentials: error: openssl {argv[0]} failed: {proc.stderr.strip().splitlines()[-1:]}")


def make_tls(out: Path, identities: list[str], router_hosts: list[str], days: int = 365) -> None:
    """A private CA and one EC P-256 key + certificate per identity (CN = identity)."""
    out.mkdir(parents=True, exist_ok=True)
    ca_key, ca_pem = out / "ca.key", out / "ca.pem"
    _openssl("req", "-x509", "-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:prime256v1", "-nodes",
             "-keyout", str(ca_key), "-out", str(ca_pem), "-days", str(days), "-subj", "/CN=hnrn-ca")
    for name in ["router", *identities]:
        key, csr, pem, ext = (out / f"{name}{s}" for s in (".key", ".csr", ".pem", ".ext"))
        _openssl("req", "-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:prime256v1", "-nodes",
                 "-keyout", str(key), "-out", str(csr), "-subj", f"/CN={name}")
        sans = [f"IP:{h}" if h.replace(".", "").isdigit() or ":" in h else f"DNS:{h}" for h in router_hosts]
        ext.write_text(("subjectAltName=" + ",".join(sans) + "\n" if name == "router" else "") + "basicConstraints=CA:FALSE\n")
        _openssl("x509", "-req", "-in", str(csr), "-CA", str(ca_pem), "-CAkey", str(ca_key), "-CAcreateserial",
                 "-out", str(pem), "-days", str(days), "-extfile", str(ext))
        csr.unlink()
        ext.unlink()
        os.chmod(key, 0o600)
    os.chmod(ca_key, 0o600)


def _common(mode: str) -> dict:
    # Same queue as the local launcher (services/transport.py: TX_QUEUE_BATCHES): DROP sensor
    # streams survive a briefly descheduled subscriber. The router refuses messages over 16 MiB
    # (weights are a few MB at most), so a rogue cannot make it buffer gigabytes.
    return {"mode": mode, "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": False}},
            "transport": {"link": {"tx": {"queue": {"size": {"data": 16}}}, "rx": {"max_message_size": MAX_MESSAGE_BYTES}}}}


def write_deployment(out: Path, dep: Deployment, auth: str = "usrpwd", router_hosts: list[str] | None = None,
                     router_port: int = 7447, listen_host: str = "0.0.0.0", install_dir: Path | None = None) -> dict[str, Path]:
    """Write every file; returns {identity: config path} (identity "router" for the router)."""
    if auth not in ("usrpwd", "tls"):
        raise SystemExit(f"make_credentials: error: --auth must be usrpwd or tls, not {auth!r}")
    router_hosts = router_hosts or ["127.0.0.1"]
    out.mkdir(parents=True, exist_ok=True)
    inst = (install_dir or out).resolve()
    users = dep.users()
    proto = "tls" if auth == "tls" else "tcp"
    router = _common("router")
    router["listen"] = {"endpoints": [f"{proto}/{listen_host}:{router_port}"]}
    router["access_control"] = build_acl(dep, "cert_common_names" if auth == "tls" else "usernames")
    passwords = {u: secrets.token_urlsafe(18) for u in users}
    if auth == "usrpwd":
        _write_private(out / "passwords.txt", "".join(f"{u}:{p}\n" for u, p in passwords.items()))
        _merge(router, {"transport": {"auth": {"usrpwd": {"dictionary_file": str(inst / "passwords.txt")}}}})
    else:
        make_tls(out / "tls", users, router_hosts)
        tls = inst / "tls"
        _merge(router, {"transport": {"link": {"tls": {"root_ca_certificate": str(tls / "ca.pem"), "enable_mtls": True,
                                                       "listen_private_key": str(tls / "router.key"),
                                                       "listen_certificate": str(tls / "router.pem")}}}})
    paths = {"router": out / "router.json5"}
    paths["router"].write_text(json.dumps(router, indent=2) + "\n")
    for u in users:
        conf = _common("client")
        conf["connect"] = {"endpoints": [f"{proto}/{h}:{router_port}" for h in router_hosts]}
        if auth == "usrpwd":
            _merge(conf, {"transport": {"auth": {"usrpwd": {"user": u, "password": passwords[u]}}}})
        else:
            tls = inst / "tls"
            _merge(conf, {"transport": {"link": {"tls": {"root_ca_certificate": str(tls / "ca.pem"), "enable_mtls": True,
                                                         "connect_private_key": str(tls / f"{u}.key"),
                                                         "connect_certificate": str(tls / f"{u}.pem")}}}})
        paths[u] = out / f"{u}.json5"
        _write_private(paths[u], json.dumps(conf, indent=2) + "\n")
    return paths


def robot_names(spec: str) -> tuple[str, ...]:
    """`8` -> robot0..robot7; `a,b,c` -> those names."""
    if spec.isdigit():
        return tuple(f"robot{i}" for i in range(int(spec)))
    names = tuple(s.strip() for s in spec.split(",") if s.strip())
    if not names:
        raise SystemExit("make_credentials: error: --robots needs a count or a comma-separated list of names")
    return names


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m deploy.security.make_credentials", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--out", type=Path, required=True, help="directory to write configs and secrets into")
    p.add_argument("--worlds", default="w0", help="comma-separated world names (default w0)")
    p.add_argument("--robots", default="8", help="robot count (robot0..) or comma-separated robot names")
    p.add_argument("--auth", choices=["usrpwd", "tls"], default="tls", help="user/password over tcp, or mutual TLS")
    p.add_argument("--router-host", action="append", help="address clients use to reach the router (repeatable)")
    p.add_argument("--router-port", type=int, default=7447)
    p.add_argument("--install-dir", type=Path, help="where the files will live on the hosts (default: --out)")
    args = p.parse_args(argv)
    if not 0 < args.router_port < 65536:
        print("make_credentials: error: --router-port must be in 1..65535", file=sys.stderr)
        return 2
    dep = Deployment(worlds=tuple(w for w in args.worlds.split(",") if w), robots=robot_names(args.robots))
    paths = write_deployment(args.out, dep, args.auth, args.router_host, args.router_port, install_dir=args.install_dir)
    print(f"wrote {len(paths)} configs ({args.auth}) to {args.out}: router.json5 and one per identity")
    return 0


if __name__ == "__main__":
    sys.exit(main())
