# The jobs behind `wam reproduce TARGET`, declared as data.
#
# A target is an ordered list of steps. A step is one plain `wam ...` command (`run`, split like a
# shell line, then each word formatted with the variables below), the files it writes (`outputs`)
# and, optionally, `stdout:` (a file that keeps the command's standard output), `restart: true`
# (the command refuses an existing output, so an unfinished output of an interrupted run is removed
# before it runs again) and `for:` (one step per combination of the listed values; the names are
# formatted with them too). A word that fills to the empty string is left out.
#
# Output kinds: `store` (a sample store: its zarr.json), `run` (a `wam train` run folder whose
# config.json says done or early-stopped), `file` and `dir` (exist, non-empty).
#
# Every command-line flag that `wam reproduce` writes lives in this file, so a renamed flag is a
# one-line change here; tests/cli/test_reproduce.py parses every step with the real `wam` parser.

# Flag that time-boxes a subcommand: `wam reproduce` appends it with the seconds left.
budget_flags:
  train: --time-budget-s
  plan train-sac: --time-budget-s
  plan evaluate: --time-budget-s

# Defaults: the settings behind the results in docs/ (paper-sized stores, the paper's training
# protocol). `wam reproduce TARGET --set NAME=VALUE` overrides any of them. `work` is `--work`;
# `workers: auto` is the CPU count less one.
variables:
  seed: 0
  device: auto            # torch device of training, evaluation and planning
  sim_device: cuda        # Warp device of the particle simulators (MPM, DEM)
  workers: auto
  # MinSlope stores (340 episodes x 300 scoops = 102,000 ROI-10 samples, 71,400 train)
  episodes: 340
  max_scoops: 300
  global_episodes: 16     # Global-60 samples are 300 x 300 cells: 36 times a ROI-10 sample
  # world models
  epochs: 100
  batch_size: 32
  row_model: dignet-l     # the model of every cross-domain row
  evaluate_flag: "--latency"  # one more `wam evaluate` flag: --no-latency skips timing the model
  # Table V
  plan_episodes: 32
  sac_steps: 300000
  # Newton MPM row
  mpm_episodes: 130
  mpm_scoops: 4
  mpm_envs: 38
  mpm_spacing: 0.2
  # field-log row (a simulated loader log)
  field_events: 200
  field_seed: 7
  field_epochs: 60
  # DEM row (>= 1,500 scoops, like the paper's Isaac Sim row)
  dem_episodes: 470
  dem_scoops: 4
  dem_envs: 38
  # released artefacts (wam release): the small sample store's size
  release_samples: 64
  # Chrono row (>= 500 scoops)
  chrono_episodes: 125
  chrono_scoops: 4
  chrono_format: gpu-csv

steps:
  # ---- MinSlope ----
  minslope-roi10:
    run: wam generate minslope --out {work}/stores/minslope-roi10.zarr --episodes {episodes}
         --max-scoops {max_scoops} --workers {workers} --seed {seed} --roi 10 --no-progress
    outputs: {store: "{work}/stores/minslope-roi10.zarr"}
  minslope-roi5:
    run: wam generate minslope --out {work}/stores/minslope-roi5.zarr --episodes {episodes}
         --max-scoops {max_scoops} --workers {workers} --seed {seed} --roi 5 --no-progress
    outputs: {store: "{work}/stores/minslope-roi5.zarr"}
  minslope-global60:
    run: wam generate minslope --out {work}/stores/minslope-global60.zarr --episodes {global_episodes}
         --max-scoops {max_scoops} --workers {workers} --seed {seed} --roi 60 --no-progress
    outputs: {store: "{work}/stores/minslope-global60.zarr"}
  validate-minslope-roi10:
    run: wam validate {work}/stores/minslope-roi10.zarr
  train-minslope:
    run: wam train --data {work}/stores/minslope-roi10.zarr --model {row_model}
         --out {work}/runs/minslope-{row_model} --epochs {epochs} --batch-size {batch_size}
         --device {device} --seed {seed}
    outputs: {run: "{work}/runs/minslope-{row_model}"}
  train-arch-{model}:
    for: {model: [unet, resunet, dignet-s, terrain-jepa]}
    run: wam train --data {work}/stores/minslope-roi10.zarr --model {model} --out {work}/runs/arch-{model}
         --epochs {epochs} --batch-size {batch_size} --device {device} --seed {seed}
    outputs: {run: "{work}/runs/arch-{model}"}
  train-inputs-{name}:
    for: {name: [H, HN, HA], inputs: [H, H+N, H+A]}
    zip: true
    run: wam train --data {work}/stores/minslope-roi10.zarr --model {row_model} --inputs {inputs}
         --out {work}/runs/inputs-{name} --epochs {epochs} --batch-size {batch_size} --device {device}
         --seed {seed}
    outputs: {run: "{work}/runs/inputs-{name}"}
  train-spatial-{roi}:
    for: {roi: [roi5, global60]}
    run: wam train --data {work}/stores/minslope-{roi}.zarr --model {row_model} --out {work}/runs/spatial-{roi}
         --epochs {epochs} --batch-size {batch_size} --device {device} --seed {seed}
    outputs: {run: "{work}/runs/spatial-{roi}"}
  evaluate-{run}-{split}:
    for: {run: ["minslope-{row_model}", arch-unet, arch-resunet, arch-dignet-s, arch-terrain-jepa, inputs-H,
                inputs-HN, inputs-HA, spatial-roi5, spatial-global60], split: [val, test]}
    run: wam evaluate {work}/runs/{run} --split {split} --device {device} {evaluate_flag}
    outputs: {file: "{work}/runs/{run}/metrics_{split}.json"}
  table-arch:
    run: wam table {work}/runs/minslope-{row_model} {work}/runs/arch-unet {work}/runs/arch-resunet
         {work}/runs/arch-dignet-s {work}/runs/arch-terrain-jepa --kind arch --split val
         --out {work}/tables/prediction
    outputs: {file: "{work}/tables/prediction/arch.md"}
  table-inputs:
    run: wam table {work}/runs/inputs-H {work}/runs/inputs-HN {work}/runs/inputs-HA
         {work}/runs/minslope-{row_model} --kind inputs --split val --out {work}/tables/prediction
    outputs: {file: "{work}/tables/prediction/inputs.md"}
  table-spatial:
    run: wam table {work}/runs/spatial-roi5 {work}/runs/minslope-{row_model} {work}/runs/spatial-global60
         --kind spatial --split val --out {work}/tables/prediction
    outputs: {file: "{work}/tables/prediction/spatial.md"}
  table-minslope-row:
    run: wam table {work}/runs/minslope-{row_model} --kind cross-domain --split test --out {work}/tables/minslope
    outputs: {file: "{work}/tables/minslope/cross_domain.md"}

  # ---- Table V ----
  train-proposal:
    run: wam plan train-proposal --data simulate --out {work}/runs/proposal --workers {workers}
         --device {device} --seed {seed}
    outputs: {file: "{work}/runs/proposal/proposal.safetensors"}
  train-sac:
    run: wam plan train-sac --out {work}/runs/sac --steps {sac_steps} --device {device} --seed {seed}
    outputs: {file: "{work}/runs/sac/sac_final.zip"}
  table5:
    run: wam plan evaluate --policies diffusion-direct,wam,geometric-heuristic,geometric-wm,sac
         --episodes {plan_episodes} --proposal {work}/runs/proposal --world-model {work}/runs/minslope-{row_model}
         --sac {work}/runs/sac --workers {workers} --device {device} --out {work}/table5
    outputs: {file: "{work}/table5/table5.md"}
  bench-plan-{policy}:
    for: {policy: [wam, geometric-wm]}
    run: wam bench plan --policy {policy} --proposal {work}/runs/proposal
         --world-model {work}/runs/minslope-{row_model} --device {device} --decisions 100
    stdout: "{work}/table5/bench_plan_{policy}.txt"
    outputs: {file: "{work}/table5/bench_plan_{policy}.txt"}

  # ---- released artefacts (wam release; publish {work}/release, then wam fetch NAME --from URL) ----
  release-minslope-{name}:
    for: {name: ["{row_model}", dignet-s], run: ["minslope-{row_model}", arch-dignet-s]}
    zip: true
    run: wam release {work}/runs/{run} --name minslope-{name} --out {work}/release
    outputs: {file: "{work}/release/minslope-{name}/model.safetensors"}
  release-minslope-proposal:
    run: wam release {work}/runs/proposal --name minslope-proposal --out {work}/release
    outputs: {file: "{work}/release/minslope-proposal/proposal.safetensors"}
  release-minslope-samples:
    run: wam release {work}/stores/minslope-roi10.zarr --name minslope-roi10-samples
         --samples {release_samples} --out {work}/release
    outputs: {file: "{work}/release/minslope-roi10-samples/zarr.json"}

  # ---- speed figures (each benchmark's output is kept in a file) ----
  bench-train:
    run: wam bench train --model dignet-l --batch-size 32 --device {device}
    stdout: "{work}/speed/bench_train.txt"
    outputs: {file: "{work}/speed/bench_train.txt"}
  bench-train-compiled:
    run: wam bench train --model dignet-l --batch-size 32 --device {device} --mode eager --compile
         --compile-mode reduce-overhead --steps 300
    stdout: "{work}/speed/bench_train_compiled.txt"
    outputs: {file: "{work}/speed/bench_train_compiled.txt"}
  bench-infer-{precision}:
    for: {precision: [fp32, bf16], flag: ["", --bf16]}
    zip: true
    run: wam bench infer --model dignet-l --device {device} {flag}
    stdout: "{work}/speed/bench_infer_{precision}.txt"
    outputs: {file: "{work}/speed/bench_infer_{precision}.txt"}
  bench-minslope:
    run: wam bench minslope --workers {workers}
    stdout: "{work}/speed/bench_minslope.txt"
    outputs: {file: "{work}/speed/bench_minslope.txt"}
  bench-mpm-{piles}:
    for: {piles: [1, 8, 16]}
    run: wam bench mpm --device {sim_device} --spacing 0.1 --envs {piles} --seed {seed}
    stdout: "{work}/speed/bench_mpm_0.1m_{piles}piles.txt"
    outputs: {file: "{work}/speed/bench_mpm_0.1m_{piles}piles.txt"}

  # ---- Newton MPM ----
  mpm-store:
    run: wam generate mpm --out {work}/stores/mpm.zarr --device {sim_device} --spacing {mpm_spacing}
         --envs {mpm_envs} --episodes {mpm_episodes} --scoops {mpm_scoops} --seed {seed}
    outputs: {store: "{work}/stores/mpm.zarr"}

  # ---- field logs ----
  field-log:
    run: wam generate field-logs --out {work}/field/sim.bag --events {field_events} --seed {field_seed} --quiet
    restart: true
    outputs: {dir: "{work}/field/sim.bag"}
  field-store:
    run: wam convert field-logs {work}/field/sim.bag --out {work}/stores/field.zarr
         --report {work}/field/report.json --quiet
    restart: true
    outputs: {store: "{work}/stores/field.zarr", file: "{work}/field/report.json"}

  # ---- DEM (wam generate dem) ----
  dem-store:
    run: wam generate dem --out {work}/stores/dem.zarr --episodes {dem_episodes} --scoops {dem_scoops}
         --device {sim_device} --envs {dem_envs} --seed {seed}
    outputs: {store: "{work}/stores/dem.zarr"}

  # ---- Chrono-style files (wam generate chrono-style, wam convert chrono) ----
  chrono-files:
    run: wam generate chrono-style --out {work}/chrono/files --format {chrono_format}
         --episodes {chrono_episodes} --scoops {chrono_scoops} --workers {workers} --seed {seed}
    outputs: {dir: "{work}/chrono/files"}
  chrono-store:
    run: wam convert chrono {work}/chrono/files --out {work}/stores/chrono.zarr
         --report {work}/chrono/report.json
    restart: true
    outputs: {store: "{work}/stores/chrono.zarr", file: "{work}/chrono/report.json"}

  # ---- the steps every cross-domain row shares: validate, inspect, train, evaluate, table ----
  validate-{domain}:
    for: {domain: [mpm, field, dem, chrono]}
    run: wam validate {work}/stores/{domain}.zarr
  inspect-{domain}:
    for: {domain: [mpm, field, dem, chrono]}
    run: wam inspect {work}/stores/{domain}.zarr
    stdout: "{work}/stores/{domain}-inspect.txt"
    outputs: {file: "{work}/stores/{domain}-inspect.txt"}
  train-{domain}:
    for: {domain: [mpm, dem, chrono]}
    run: wam train --data {work}/stores/{domain}.zarr --model {row_model} --out {work}/runs/{domain}-{row_model}
         --epochs {epochs} --batch-size {batch_size} --device {device} --seed {seed}
    outputs: {run: "{work}/runs/{domain}-{row_model}"}
  train-field:
    run: wam train --data {work}/stores/field.zarr --model {row_model} --out {work}/runs/field-{row_model}
         --epochs {field_epochs} --batch-size {batch_size} --device {device} --seed {seed}
    outputs: {run: "{work}/runs/field-{row_model}"}
  evaluate-{domain}-{split}:
    for: {domain: [mpm, field, dem, chrono], split: [val, test]}
    run: wam evaluate {work}/runs/{domain}-{row_model} --split {split} --device {device} {evaluate_flag}
    outputs: {file: "{work}/runs/{domain}-{row_model}/metrics_{split}.json"}
  picture-{domain}:
    for: {domain: [mpm, dem, chrono]}
    run: wam evaluate {work}/runs/{domain}-{row_model} --split test --device {device} --no-latency
         --out {work}/tables/{domain}/metrics_test_picture.json --png {work}/tables/{domain}/test_samples.png
    outputs: {file: "{work}/tables/{domain}/test_samples.png"}
  table-{domain}-row:
    for: {domain: [mpm, field, dem, chrono]}
    run: wam table {work}/runs/{domain}-{row_model} --kind cross-domain --split test --out {work}/tables/{domain}
    outputs: {file: "{work}/tables/{domain}/cross_domain.md"}

targets:
  minslope-row:
    help: the cross-domain table's MinSlope row (ROI-10 store, dignet-l, test split)
    steps: [minslope-roi10, validate-minslope-roi10, train-minslope, "evaluate-minslope-{row_model}-val",
            "evaluate-minslope-{row_model}-test", table-minslope-row]
  prediction-tables:
    help: the paper's architecture, input-ablation and spatial-support tables on MinSlope, and its MinSlope row
    # Each run is evaluated right after its training, so a budget that ends early leaves evaluated runs.
    steps: [minslope-roi10, validate-minslope-roi10, minslope-roi5, minslope-global60,
            train-minslope, evaluate-minslope-*, train-arch-unet, evaluate-arch-unet-*,
            train-arch-resunet, evaluate-arch-resunet-*, train-arch-dignet-s, evaluate-arch-dignet-s-*,
            train-arch-terrain-jepa, evaluate-arch-terrain-jepa-*, train-inputs-H, evaluate-inputs-H-*,
            train-inputs-HN, evaluate-inputs-HN-*, train-inputs-HA, evaluate-inputs-HA-*,
            train-spatial-roi5, evaluate-spatial-roi5-*, train-spatial-global60, evaluate-spatial-global60-*,
            table-arch, table-inputs, table-spatial, table-minslope-row]
  table5:
    help: Table V, closed-loop depletion of the 32 MinSlope test piles by the five policies
    steps: [minslope-roi10, train-minslope, train-proposal, train-sac, table5, bench-plan-*]
  release:
    help: the released MinSlope artefacts (dignet-l, dignet-s, the proposal DDPM, a small sample store) in WORK/release
    steps: [minslope-roi10, validate-minslope-roi10, train-minslope, "evaluate-minslope-{row_model}-*",
            train-arch-dignet-s, evaluate-arch-dignet-s-*, train-proposal, release-*]
  speed:
    help: the speed figures (training and inference of dignet-l, MinSlope generation, Newton MPM at 0.1 m)
    steps: [bench-train, bench-train-compiled, bench-infer-*, bench-minslope, bench-mpm-*]
  mpm-row:
    help: the Newton MPM row (GPU store at 0.2 m, dignet-l, test split)
    steps: [mpm-store, validate-mpm, inspect-mpm, train-mpm, evaluate-mpm-*, picture-mpm, table-mpm-row]
  field-row:
    help: the field-log row (a simulated loader log converted like a real one, dignet-l, test split)
    steps: [field-log, field-store, validate-field, inspect-field, train-field, evaluate-field-*, table-field-row]
  dem-row:
    help: the Warp DEM row (GPU store, dignet-l, test split)
    steps: [dem-store, validate-dem, inspect-dem, train-dem, evaluate-dem-*, picture-dem, table-dem-row]
  chrono-row:
    help: the Chrono row (Chrono-format files from the pybullet simulator, converted; dignet-l, test split)
    steps: [chrono-files, chrono-store, validate-chrono, inspect-chrono, train-chrono, evaluate-chrono-*,
            picture-chrono, table-chrono-row]
