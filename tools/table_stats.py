"""Shared figures of the docs' table scripts: the 95% Student-t interval
across seeds and the percentage format, so that every generated table
computes them the same way."""
import statistics
import sys


def t975(df):
    """The two-sided 95% quantile of Student's t with `df` degrees of freedom."""
    table = [12.7062, 4.3027, 3.1824, 2.7764, 2.5706, 2.4469, 2.3646, 2.3060, 2.2622, 2.2281]
    return table[df - 1] if df <= len(table) else 1.96


def half_width(values):
    """The half width of the 95% t-interval of the mean of `values` (2 or more)."""
    return t975(len(values) - 1) * statistics.stdev(values) / len(values) ** 0.5


def interval(values, digits=4):
    """`mean ± half width` across seeds; the bare mean for one value."""
    m = statistics.mean(values)
    if len(values) < 2:
        return f"{m:.{digits}f}"
    return f"{m:.{digits}f} ± {half_width(values):.{digits}f}"


def percent(rate):
    """A share as a percentage: whole numbers bare, else one decimal."""
    p = 100 * rate
    return f"{p:.0f}%" if abs(p - round(p)) < 1e-9 else f"{p:.1f}%"


def plot_args(argv, usage):
    """A figure script's arguments, `OUT.png LABEL=FILE[,FILE...] ... [--split S]`:
    the output path, the (label, files) groups and the split (default test);
    exits with `usage` when they do not parse."""
    args, split = list(argv), "test"
    if "--split" in args:
        i = args.index("--split")
        if i + 1 >= len(args):
            sys.exit(usage)
        split = args[i + 1]
        del args[i : i + 2]
    if len(args) < 2 or any("=" not in a for a in args[1:]):
        sys.exit(usage)
    return args[0], [a.split("=", 1) for a in args[1:]], split
