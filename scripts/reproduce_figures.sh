#!/bin/bash
# the figures of the README and the closing notes, with the frozen controller
cd /work/main; . .venv/bin/activate; export OPENBLAS_NUM_THREADS=1 MUJOCO_GL=egl
O=out/final
R="python -m eval.rollout --policy baseline --seed 0"
$R --terrain flat --seconds 22 --json $O/flat.json --plots $O/flat --video $O/flat.mp4 > $O/flat.log 2>&1
$R --terrain flat --seconds 22 --no-mpc --json $O/flat_nompc.json > $O/flat_nompc.log 2>&1
$R --terrain flat --seconds 22 --no-wrench-transition --json $O/flat_notrans.json > $O/flat_notrans.log 2>&1
$R --terrain flat --seconds 22 --no-mpc --no-wrench-transition --json $O/flat_nompc_notrans.json > $O/flat_nompc_notrans.log 2>&1
for t in grass rough gravel; do $R --terrain $t --seconds 26 --json $O/$t.json --plots $O/$t > $O/$t.log 2>&1; done
$R --terrain mattress --seconds 72 --json $O/mattress.json --plots $O/mattress > $O/mattress.log 2>&1
$R --terrain mattress --seconds 72 --no-stabilization --json $O/mattress_nostab.json --plots $O/mattress_nostab > $O/mattress_nostab.log 2>&1
$R --terrain mattress --seconds 72 --no-mpc --json $O/mattress_nompc.json > $O/mattress_nompc.log 2>&1
$R --terrain flat --stand --seconds 10 --json $O/stand.json > $O/stand.log 2>&1
$R --terrain flat --stand --seconds 4 --push 1.0,150,0,0.1 --json $O/stand_push_sag.json > $O/stand_push_sag.log 2>&1
$R --terrain flat --stand --seconds 4 --push 1.0,0,100,0.1 --json $O/stand_push_lat.json > $O/stand_push_lat.log 2>&1
python -m eval.push_recovery --json $O/push_recovery.json > $O/push_recovery.log 2>&1
python -m eval.mpc_sensitivity --seconds 12 --json $O/mpc_sensitivity.json --markdown $O/mpc_sensitivity.md > $O/mpc_sensitivity.log 2>&1
python -m eval.cop_circle --json $O/cop_circle.json --plots $O > $O/cop_circle.log 2>&1
python -m eval.estimator --terrain flat --seconds 12 --seed 0 --json $O/estimator.json --plots $O > $O/estimator.log 2>&1
echo done > $O/DONE
