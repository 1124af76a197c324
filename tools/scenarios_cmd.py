"""`hnrn scenarios`: the registry, one line a family."""

from __future__ import annotations

import json

from hnrn_core.scenarios import list_scenarios


def add_arguments(p):
    p.add_argument("--json", action="store_true", help="print the families as JSON")


def run(args):
    fams = list_scenarios()
    if args.json:
        print(json.dumps([{"family": f.name, "name": f"{f.name}-N", "description": f.description, "paper_sizes": list(f.paper_sizes)} for f in fams]))
        return 0
    for f in fams:
        sizes = f" (paper: N = {'/'.join(map(str, f.paper_sizes))})" if f.paper_sizes else ""
        print(f"{f.name + '-N':<14} {f.description}{sizes}")
    return 0
