#!/usr/bin/env bash
# Reproduces every controller figure quoted in the README (writes out/final/). About 30 min on 2 cores, the benchmarks included.
set -u
cd "$(dirname "${BASH_SOURCE[0]}")/.."
source scripts/setup.sh
O=out/final
mkdir -p $O
R=".venv/bin/python -m eval.rollout --policy baseline --seed 0"
P=.venv/bin/python
$R --terrain flat --seconds 22 --json $O/flat.json --plots $O/flat --video $O/flat.mp4
$R --terrain flat --seconds 22 --no-mpc --json $O/flat_nompc.json
$R --terrain flat --seconds 22 --no-wrench-transition --json $O/flat_notrans.json
$R --terrain flat --seconds 22 --no-mpc --no-wrench-transition --json $O/flat_nompc_notrans.json
for t in grass rough gravel; do $R --terrain $t --seconds 26 --json $O/$t.json --plots $O/$t; done
$R --terrain mattress --seconds 72 --json $O/mattress.json --plots $O/mattress
$R --terrain mattress --seconds 72 --no-early-touchdown --json $O/mattress_noearly.json --plots $O/mattress_noearly
$R --terrain mattress --seconds 72 --no-mpc --json $O/mattress_nompc.json --plots $O/mattress_nompc
$R --terrain mattress --seconds 72 --no-stabilization --json $O/mattress_nostab.json --plots $O/mattress_nostab
$R --terrain mattress --seconds 72 --no-mpc --no-stabilization --json $O/mattress_nompc_nostab.json \
    --plots $O/mattress_nompc_nostab
$R --terrain flat --stand --seconds 10 --json $O/stand.json
$R --terrain flat --stand --seconds 4 --push 1.0,150,0,0.1 --json $O/stand_push_sag.json
$R --terrain flat --stand --seconds 4 --push 1.0,0,100,0.1 --json $O/stand_push_lat.json
$P -m eval.push_recovery --policy assets/policies/push_reg/model.zip --kinds baseline rules policy --json $O/push_recovery.json
$P -m studies.mpc_sensitivity --seconds 12 --json $O/mpc_sensitivity.json --markdown $O/mpc_sensitivity.md
$P -m eval.cop_circle --json $O/cop_circle.json --plots $O
$P -m eval.estimator --terrain flat --seconds 12 --seed 0 --json $O/estimator.json --plots $O
$P -m eval.bench --json $O/bench.json
