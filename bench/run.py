"""All the benchmarks, one table: each figure beside its baseline or peer from the same run.

    python bench/run.py [--quick] [--markdown] [--only 1,3,7]

Install the peers first for benchmarks 1 and 7 (``pip install '.[bench]'``; magcc needs Python
3.11+); without them those rows say so. Nothing here fails: the ``met`` column says which targets
are met. The machine line at the top says where the figures came from.
"""

import time

import common

BENCHMARKS = (
    (1, "accuracy"),
    (2, "time_to_calibrate"),
    (3, "protocol_throughput"),
    (4, "register_latency"),
    (5, "startup"),
    (6, "memory"),
    (7, "fit_speed"),
    (8, "onboard_vs_host"),
    (9, "variants"),
    (10, "vehicles"),
)


def main():
    p = common.parser(__doc__)
    p.add_argument("--only", default=None, help="comma-separated benchmark numbers")
    args = p.parse_args()
    only = {int(x) for x in args.only.split(",")} if args.only else None
    rows, took = [], []
    for number, name in BENCHMARKS:
        if only and number not in only:
            continue
        start = time.perf_counter()
        module = __import__(name)
        rows.extend(module.run(quick=args.quick))
        took.append("{} {:.0f} s".format(number, time.perf_counter() - start))
    print("machine: " + common.machine())
    print("command: python bench/run.py" + (" --quick" if args.quick else "") +
          (" --only " + args.only if args.only else ""))
    print()
    print(common.markdown(rows) if args.markdown else common.table(rows))
    print()
    met = [r.met for r in rows if r.met is not None]
    print("targets met: {} of {}; time per benchmark: {}".format(sum(met), len(met), ", ".join(took)))


if __name__ == "__main__":
    main()
