"""``adaptarm robots``: the built-in robots with their joint and parameter counts."""

from __future__ import annotations


def add_parser(sub) -> None:
    """Register ``adaptarm robots`` (with ``--markdown``)."""
    p = sub.add_parser("robots", help="list the built-in robots", description=__doc__)
    p.add_argument(
        "--markdown", action="store_true", help="print a Markdown table (for the README)"
    )
    p.set_defaults(func=main)


def robot_table() -> list[tuple[str, int, int, str]]:
    """(name, joints n, row-decoupled parameters p, description) of every built-in robot.

    URDF robots are counted after the per-row base-parameter reduction (the default).
    """
    from adaptarm.models import available_models, get_model

    rows = []
    for name, desc in available_models().items():
        model = get_model(name)
        rows.append((name, model.dof, model.n_parameters, desc))
    return rows


def main(args) -> int:
    """Print the table of built-in robots; exit status 0."""
    rows = robot_table()
    if args.markdown:
        print("| robot | joints | parameters | description |")
        print("|---|---|---|---|")
        for name, n, p, desc in rows:
            print(f"| `{name}` | {n} | {p} | {desc} |")
        return 0
    w = max(len("name"), *(len(r[0]) for r in rows))
    print(f"{'name':<{w}}  {'joints':>6}  {'parameters':>10}  description")
    for name, n, p, desc in rows:
        print(f"{name:<{w}}  {n:>6}  {p:>10}  {desc}")
    return 0
