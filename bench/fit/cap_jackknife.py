#!/usr/bin/python3
"""Why --prior says PRIOR_MISMATCH on 40-degree caps of the real ck-explorer capture: each cap is
re-checked with the full capture's fit as the prior, and its b compared with the full fit's in
units of (a) the stddev magcal reports (a jackknife over hash-assigned groups), (b) a block
jackknife over 10 contiguous stretches of time, and (c) the cap thinned to every 4th sample.
Figures in fit/README.md, "Prior". usage: cap_jackknife.py [MAGCAL]  (default build/programs/magcal)
"""
import json, os, subprocess, sys, tempfile
import numpy as np
M = os.path.abspath(sys.argv[1] if len(sys.argv) > 1 else "build/programs/magcal")
CAP = os.path.join(os.path.dirname(os.path.abspath(__file__)), "../../testdata/ck-explorer-accmag/acc_mag_log.csv")
def fit(path, prior=None):
    args = [M, "fit", "--units", "gauss"] + (["--prior", prior] if prior else []) + [path]
    r = subprocess.run(args, capture_output=True, text=True)
    return json.loads(r.stdout)
full = fit(CAP)
os.chdir(tempfile.mkdtemp(prefix="magcal-caps-"))
json.dump(full, open("full.json", "w"))
K = np.array(full["calibration"]["K"]); b = np.array(full["calibration"]["b"])
data = np.loadtxt(CAP, delimiter=",", skiprows=1)[:, 3:6]
u = (data - b) @ K.T
u /= np.linalg.norm(u, axis=1)[:, None]
half = np.radians(40)
# cap centres: the sample directions of a coarse set, kept if the cap holds >= 1500 samples
rng = np.random.default_rng(0)
centres = []
for c in np.vstack([np.eye(3), -np.eye(3), rng.normal(size=(20, 3))]):
    c = c / np.linalg.norm(c)
    sel = u @ c >= np.cos(half)
    if sel.sum() >= 1500 and all(np.dot(c, d) < np.cos(np.radians(30)) for d in centres):
        centres.append(c)
print("full b", b, "b_std", full["calibration"]["b_stddev"], "sigma", full["noise"]["sigma"])
def write(rows, path):
    np.savetxt(path, rows, delimiter=",", header="mx,my,mz", comments="", fmt="%.6f")
for k, c in enumerate(centres):
    sel = np.where(u @ c >= np.cos(half))[0]          # in time order
    write(data[sel], f"cap{k}.csv")
    r = fit(f"cap{k}.csv", "full.json")
    bc = np.array(r["calibration"]["b"]); sc = np.array(r["calibration"]["b_stddev"])
    issues = [i["code"] for i in r["quality"]["issues"]]
    # block jackknife: 10 contiguous time blocks, each left out once
    blocks = np.array_split(sel, 10)
    reps = []
    for j in range(10):
        keep = np.concatenate([blocks[i] for i in range(10) if i != j])
        write(data[keep], f"cap{k}_b{j}.csv")
        reps.append(np.array(fit(f"cap{k}_b{j}.csv", "full.json")["calibration"]["b"]))
    reps = np.array(reps)
    block_sd = np.sqrt(9 / 10 * ((reps - reps.mean(0)) ** 2).sum(0))
    # thinning: every 4th sample
    write(data[sel[::4]], f"cap{k}_thin.csv")
    rt = fit(f"cap{k}_thin.csv", "full.json")
    print(f"cap {k} n={len(sel)} issues={issues}")
    print("   db/reported sd  ", np.round((bc - b) / sc, 1), " reported sd", sc)
    print("   block-jackknife sd", block_sd, " db/block sd", np.round((bc - b) / block_sd, 1))
    print("   thin/4: db", np.array(rt["calibration"]["b"]) - b, "sd", rt["calibration"]["b_stddev"], "vs full-cap db", bc - b)
