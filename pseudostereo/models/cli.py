"""``pseudostereo models``: list the registered backbones with their parameter counts and properties."""
from __future__ import annotations

import json

from .layers import count_parameters
from .registry import create_model, list_models, model_entrypoint


def add_parser(subparsers) -> None:
    p = subparsers.add_parser("models", help="list the registered stereo backbones",
                              description="List the registered stereo backbones (name, parameters, max_disp, "
                                          "size multiple, description).")
    p.add_argument("pattern", nargs="?", default="*", help="shell-style name pattern (default: all)")
    p.add_argument("--json", action="store_true", help="print JSON instead of a table")
    p.set_defaults(func=run)


def run(args) -> int:
    from ..cli import CLIError

    names = list_models(args.pattern)
    if not names:
        raise CLIError(f"no registered model matches {args.pattern!r}; known: {', '.join(list_models())}")
    rows = []
    for name in names:
        model = create_model(name)
        doc = (model_entrypoint(name).__doc__ or "").strip().splitlines()
        rows.append({"name": name, "params": count_parameters(model), "max_disp": model.max_disp,
                     "size_multiple": model.size_multiple, "description": doc[0] if doc else ""})
    if args.json:
        print(json.dumps(rows, indent=2))
        return 0
    print(f"{'name':<28}{'params':>12}{'max_disp':>10}{'multiple':>10}  description")
    for r in rows:
        print(f"{r['name']:<28}{r['params']:>12,}{r['max_disp']:>10}{r['size_multiple']:>10}  {r['description']}")
    return 0
