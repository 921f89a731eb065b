"""Command line: ``python -m pitrepro {figures,bench,fit} ...``.

- ``figures [--fast] [--only NAME ...]``: execute the notebooks (all, or the named ones) and regenerate
  ``figures/``; stops at the first failing notebook with a non-zero exit status.
- ``bench [NAME ...] [--json]``: run benchmarks, print median / 99th-percentile figures.
- ``fit demo.csv -o policy.json [--n-basis M] [--gamma G]``: encode a demonstration as an invariant policy.
"""

import argparse
import sys


def _figures(args) -> int:
    from pitrepro.notebooks import NotebookError, find_notebook, list_notebooks, run_notebook

    try:
        sources = [find_notebook(n) for n in args.only] if args.only else list_notebooks()
    except ValueError as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    for source in sources:
        print(f"running {source.name} ({'fast' if args.fast else 'full'} mode) ...", flush=True)
        try:
            target = run_notebook(str(source), fast=args.fast)
        except NotebookError as error:
            print(f"FAILED: {source.name}\n{error}", file=sys.stderr)
            return 1
        print(f"  ok -> {target}", flush=True)
    return 0


def _bench(args) -> int:
    from pitrepro import bench

    try:
        results = bench.run(args.names)
    except ValueError as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    print(bench.to_json(results) if args.json else bench.format_table(results))
    return 0


def _fit(args) -> int:
    from pitrepro.data import load_demo
    from pitrepro.representation import DEFAULT_GAMMA, DEFAULT_N_BASIS, InvariantPolicy

    try:
        demo = load_demo(args.demo)
        policy = InvariantPolicy.fit(
            demo.positions,
            demo.quaternions,
            demo.dt,
            n_basis=args.n_basis if args.n_basis is not None else DEFAULT_N_BASIS,
            gamma=args.gamma if args.gamma is not None else DEFAULT_GAMMA,
        )
        policy.save(args.output)
    except (ValueError, OSError) as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    print(f"wrote {args.output}: {policy.n_basis} basis functions, phase length {policy.length:.4f}")
    return 0


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m pitrepro", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)

    figures = sub.add_parser("figures", help="execute the notebooks and regenerate figures/")
    figures.add_argument("--fast", action="store_true", help="short runs (sets PITREPRO_FAST=1)")
    figures.add_argument("--only", nargs="+", metavar="NAME", help="notebook name or number prefix, e.g. 01")
    figures.set_defaults(func=_figures)

    bench = sub.add_parser("bench", help="run benchmarks")
    bench.add_argument("names", nargs="*", metavar="NAME", help="benchmark names (default: all)")
    bench.add_argument("--json", action="store_true", help="print one JSON object")
    bench.set_defaults(func=_bench)

    fit = sub.add_parser("fit", help="encode a demonstration CSV as an invariant policy JSON")
    fit.add_argument("demo", help="CSV with header t,x,y,z,qw,qx,qy,qz (or a shipped demo name)")
    fit.add_argument("-o", "--output", required=True, help="policy file to write (JSON)")
    fit.add_argument("--n-basis", type=int, default=None)
    fit.add_argument("--gamma", type=float, default=None)
    fit.set_defaults(func=_fit)

    args = parser.parse_args(argv)
    return args.func(args)


if __name__ == "__main__":
    sys.exit(main())
