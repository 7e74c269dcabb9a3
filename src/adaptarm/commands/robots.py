"""``adaptarm robots``: the built-in robots with their joint and parameter counts."""

from __future__ import annotations

#: (name, joints n, row-decoupled parameters p, description) of every built-in robot, as
#: :func:`robot_table` computes them (``compute=True``; tests/test_startup.py holds the two
#: equal). Listing them needs neither NumPy nor Pinocchio, so ``adaptarm robots`` starts fast and
#: works on the core install.
BUILTIN_TABLE: tuple[tuple[str, int, int, str], ...] = (
    ("two-link-paper", 2, 8, "planar two-link arm of the paper's Section 4 (Table 1), analytic"),
    (
        "planar-3link",
        3,
        15,
        "planar three-link chain in a vertical plane (example link data), analytic",
    ),
    ("panda", 7, 185, "Franka Emika Panda, 7 arm joints (fingers locked), example-robot-data URDF"),
    ("ur5", 6, 136, "Universal Robots UR5, 6 joints, example-robot-data URDF"),
    ("xarm7", 7, 188, "UFactory xArm7, 7 joints, example-robot-data URDF"),
    (
        "kinova",
        6,
        137,
        "Kinova Jaco 2 (j2s6s200), 6 joints of which 3 continuous, example-robot-data URDF",
    ),
    ("double-pendulum", 2, 9, "2-DoF double pendulum in a vertical plane, example-robot-data URDF"),
)


def add_parser(sub) -> None:
    """Register ``adaptarm robots`` (with ``--markdown`` and ``--compute``)."""
    p = sub.add_parser("robots", help="list the built-in robots", description=__doc__)
    p.add_argument(
        "--markdown", action="store_true", help="print a Markdown table (for the README)"
    )
    p.add_argument(
        "--compute",
        action="store_true",
        help="build every robot and count its parameters (needs the urdf extra; slower)",
    )
    p.set_defaults(func=main)


def robot_table(compute: bool = False) -> list[tuple[str, int, int, str]]:
    """(name, joints n, row-decoupled parameters p, description) of every built-in robot.

    URDF robots are counted after the per-row base-parameter reduction (the default). Without
    ``compute`` the stored :data:`BUILTIN_TABLE`; with it, every robot is built (Pinocchio).
    """
    if not compute:
        return list(BUILTIN_TABLE)
    from adaptarm.models import available_models, get_model

    rows = []
    for name, desc in available_models().items():
        model = get_model(name)
        rows.append((name, model.dof, model.n_parameters, desc))
    return rows


def main(args) -> int:
    """Print the table of built-in robots; exit status 0."""
    rows = robot_table(compute=getattr(args, "compute", False))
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
