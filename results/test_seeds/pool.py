#!/usr/bin/env python3
"""Pools the test-seed evaluations of results/test_seeds/run.sh with the seed-0 rows of the
sweeps: successes and episodes summed over seeds, Wilson 95 % interval of the pooled rate (the
interval bnbrl prints). Writes results/test_seeds/pooled.csv and prints a table. Run from the
repository root: python3 results/test_seeds/pool.py"""
import csv, math, sys
def wilson(k,n,z=1.959964):
    p=k/n; d=1+z*z/n; c=(p+z*z/(2*n))/d; h=z*math.sqrt(p*(1-p)/n+z*z/(4*n*n))/d
    return 100*(c-h),100*(c+h)
# model name in results/test_seeds/ -> the folder with its seed-0 sweep and blink CSVs, and
# the policy column of its rows there
models = {
    '26m': ('results/fovmix270_26m', 'bnbrl_plus'),
    '27m': ('results/fovmix270_27m', 'bnbrl_plus'),
    '27m_best': ('results/fovmix270_27m/best', 'bnbrl_plus'),
    '28m': ('results/fovmix270_28m', 'bnbrl_plus'),
    'gst_hh_attn_fovcur_blink_11m': ('results/fov_curriculum_blink_11m', 'gst_hh_attn'),
}
out=[]
for m,(d,policy) in models.items():
    rows=[]
    for r in csv.DictReader(open(f'{d}/fov_sweep.csv')):
        if (r['policy'] == policy and r['scenario'] == 'standard'
                and float(r['fov_deg']) in (270.0, 120.0)):
            rows.append(r)
    for r in csv.DictReader(open(f'{d}/blink.csv')):
        if r['policy']==policy and r['scenario']=='blink': rows.append(r)
    rows+=list(csv.DictReader(open(f'results/test_seeds/{m}.csv')))
    for sc,fov in (('standard',270.0),('blink',270.0),('standard',120.0)):
        sel=[r for r in rows if r['scenario']==sc and float(r['fov_deg'])==fov]
        sel.sort(key=lambda r:int(r['seed']))
        seeds=[int(r['seed']) for r in sel]
        if len(set(seeds))!=len(seeds): sys.exit(f'{m}: seeds {seeds} repeat for {sc} {fov}; rerun results/test_seeds/run.sh')
        n=sum(int(r['episodes']) for r in sel); k=sum(round(float(r['sr_pct'])*int(r['episodes'])/100) for r in sel)
        lo,hi=wilson(k,n)
        per=' / '.join(f"{float(r['sr_pct']):.1f}" for r in sel)
        print(f"{m:9s} {sc:8s} {fov:.0f} seeds {seeds} per-seed {per} pooled {100*k/n:.1f} [{lo:.1f}, {hi:.1f}] n={n}")
        out.append(dict(model=m,scenario=sc,fov_deg=fov,seeds=' '.join(map(str,seeds)),episodes=n,successes=k,sr_pct=round(100*k/n,2),sr_ci_low_pct=round(lo,2),sr_ci_high_pct=round(hi,2),per_seed_sr_pct=per,min_seed_sr_pct=min(float(r['sr_pct']) for r in sel),max_seed_sr_pct=max(float(r['sr_pct']) for r in sel)))
with open('results/test_seeds/pooled.csv','w',newline='') as f:
    w=csv.DictWriter(f,fieldnames=list(out[0].keys())); w.writeheader(); w.writerows(out)
