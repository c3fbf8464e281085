#!/bin/bash
cd /work/main
t0=$(date +%s)
el() { echo "[$(( $(date +%s) - t0 )) s] $*"; }
el start; python3 -c "import torch" && el "torch imported"
python3 -c "import mujoco" && el "mujoco imported"
hound-sim-robot --can vcan0 > /tmp/sim.out 2>&1 &
SIM=$!
for i in $(seq 1 120); do grep -q serving /tmp/sim.out && break; sleep 1; done; el "sim: $(cat /tmp/sim.out)"
timeout 400 hound-deploy --hw vcan0 --policy policies/stand.pt --duration 20 --report /tmp/stand.json --no-dashboard > /tmp/d1.out 2>&1
el "deploy rc=$?"; cat /tmp/d1.out
python3 -c "
import json; r=json.load(open('/tmp/stand.json')); print({k: r.get(k) for k in ('ticks','overruns','stopped_by','final_state','startup_failure')}); print([ (t['src'],t['dst'],t['reason']) for t in r.get('transitions',[])]); print([f['reason'] for f in r.get('faults',[])][:5]); print(r.get('startup'))" 2>&1 | cut -c1-1500
kill -INT $SIM; wait $SIM; el done
