#!/usr/bin/env python3
"""Selection table: each candidate's SR on test seeds 5-8 at 270° (standard, blink) and 120°,
its margins over the paper's 83 / 75 / 49 and the smallest one (the rule in README.md).
Reads parts/<name>_fov{270,120}.csv, writes selection.csv. Run from this folder."""
import csv, glob, math, os

rows = {}
for path in sorted(glob.glob("parts/*_fov270.csv")):
    name = os.path.basename(path)[: -len("_fov270.csv")]
    p120 = f"parts/{name}_fov120.csv"
    if not os.path.exists(p120):
        continue
    r = {}
    for p in (path, p120):
        for row in csv.DictReader(open(p)):
            key = f"{row['scenario']}_{float(row['fov_deg']):.0f}"
            r[key] = float(row["sr_pct"])
    rows[name] = r

def update(name):
    return int(name.lstrip("u"))

out = []
for name in sorted(rows, key=update):
    r = rows[name]
    m = (r["standard_270"] - 83, r["blink_270"] - 75, r["standard_120"] - 49)
    steps = update(name) * 480
    out.append([name, steps, r["standard_270"], r["blink_270"], r["standard_120"], *m, min(m)])
with open("selection.csv", "w", newline="") as f:
    w = csv.writer(f)
    w.writerow(["candidate", "global_step", "sr_270", "sr_blink", "sr_120",
                "margin_270", "margin_blink", "margin_120", "min_margin"])
    w.writerows(out)
best = max(out, key=lambda x: (x[-1], -x[1]))  # ties to the earlier checkpoint
print("| candidate | steps | 270° | blink | 120° | smallest margin |")
print("|---|---|---|---|---|---|")
for x in out:
    mark = " **chosen**" if x is best else ""
    print(f"| {x[0]}{mark} | {x[1]/1e6:.2f}M | {x[2]:.2f} | {x[3]:.2f} | {x[4]:.2f} | {x[-1]:+.2f} |")

# Do the candidates differ at all? Cochran's Q over the same 2,000 episodes (k candidates, one
# success/failure each per episode); under "all candidates have the same SR" Q ~ chi2(k - 1).

def chi2_sf(q, df):
    """P(chi2(df) > q): regularised upper incomplete gamma Q(df/2, q/2), by series/fraction."""
    a, x = df / 2.0, q / 2.0
    if x < a + 1:  # series for the lower part
        term = s = 1.0 / a
        n = a
        while term > s * 1e-15:
            n += 1
            term *= x / n
            s += term
        return 1.0 - s * math.exp(-x + a * math.log(x) - math.lgamma(a))
    b, c, d = x + 1 - a, 1e300, 1.0 / (x + 1 - a)  # Lentz continued fraction for the upper part
    h = d
    for i in range(1, 1000):
        an = -i * (i - a)
        b += 2
        d = an * d + b
        d = 1.0 / d if abs(d) > 1e-300 else 1e300
        c = b + an / c if abs(c) > 1e-300 else 1e-300
        h *= d * c
        if abs(d * c - 1) < 1e-15:
            break
    return math.exp(-x + a * math.log(x) - math.lgamma(a)) * h

names = [x[0] for x in out]
print()
print("| setting | Cochran's Q (df) | p |")
print("|---|---|---|")
for setting in ("standard_fov270", "blink_fov270", "standard_fov120"):
    cols = []
    for n in names:
        rows_ = list(csv.DictReader(open(f"outcomes/{n}/bnbrl_plus_{setting}.csv")))
        cols.append([r["outcome"] == "success" for r in rows_])
    k = len(cols)
    col_tot = [sum(c) for c in cols]
    row_tot = [sum(c[i] for c in cols) for i in range(len(cols[0]))]
    total = sum(col_tot)
    q = (k - 1) * (k * sum(t * t for t in col_tot) - total * total) / (
        k * total - sum(r * r for r in row_tot))
    print(f"| {setting} | {q:.1f} ({k - 1}) | {chi2_sf(q, k - 1):.3f} |")
