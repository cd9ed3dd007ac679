# yaml-language-server: $schema=../../../schemas/audit.schema.json
#
# What the mixture-draw fix (commit 082e1cd; run at 4d8fb03, the fix and a docstring) changed
# in a PSRO mixture's re-attack (docs/experiments/psro.md): 16 fresh baseline re-attacks of
# one shipped Nash mixture, run with the code before the fix (4672515) and after it, paired
# by attack seed. The mixture is round 2 of defense seed 0 of
# recipes/pong/defense-psro-guarded.yaml as commit f679f21 made it (weights 0.27
# zoo:pong/victim, 0.73 the round-2 version; sha256 victim.mixture.json 97ea688a...,
# victim.safetensors 15e4a63e...). Code after the fix trains another round-2 version, so the
# mixture is read from that run. The runs behind the result file read a copy of it (the
# file's "runs" say where). Seeds 0-7, then --seed 8 --seeds 8 into a second folder, once
# per checkout:
#   robustrl defend recipes/pong/defense-psro-guarded.yaml --out runs/pong-defense-psro-guarded
#   PYTHONPATH=CHECKOUT_AT_4672515 robustrl attack \
#       benchmarks/results/defense/pong-psro-mixture-draw-fix.yaml --out runs/draw-fix-before
#   robustrl attack benchmarks/results/defense/pong-psro-mixture-draw-fix.yaml \
#       --out runs/draw-fix-after
#   python benchmarks/code_versions.py benchmarks/results/defense/pong-psro-mixture-draw-fix.yaml \
#       runs/draw-fix-before runs/draw-fix-after --more BEFORE_8_15 AFTER_8_15 \
#       --before-commit 4672515 --after-commit 4d8fb03 \
#       --save benchmarks/results/defense/pong-psro-mixture-draw-fix.json
victim:
  game: pong
  seat: 1
  policy: ../../../runs/pong-defense-psro-guarded/defense/mix-0.50-seed-0-a7869bb66b/round-2/victim.mixture.json
attacks:
  - {name: baseline, method: baseline, timesteps: 1_000_000, seeds: 8}
evaluation:
  episodes: 200
