#!/usr/bin/env bash
# The GPU machine's pipeline: BIG-Net trained on a gripper's labels of settled scenes, evaluated, exported.
#
# Each stage is one command that ends inside a bounded call (the limits below leave about a minute of the
# 10-minute budget for start-up and writing); run them in order, each as its own call. State lives in $WORK
# (default /tmp/biggrasp-gpu), which must survive between the calls (back-to-back calls on one machine); the
# files worth keeping are copied to $OUT when it is set (the stage's JSON summaries, the model and its card).
#
#   scripts/gpu_pipeline.sh generate   settled s1 scenes for --time-limit $GEN_LIMIT s (whole shards; again: more)
#   scripts/gpu_pipeline.sh train      train --preload device --time-limit $TRAIN_LIMIT (again: resumes, until done)
#   scripts/gpu_pipeline.sh evaluate   small s1 (stacked), s2 and s3 test sets (other seeds), then eq. 25 errors on
#                                      s1's held-out scenes and on the test sets, beside the paper's Table II
#   scripts/gpu_pipeline.sh export     the run's network as the shipped model (core/models, float16) and its card
#   scripts/gpu_pipeline.sh all        every stage in turn (the CPU dry run)
#
# Settings (environment variables, defaults for one H100 / H200 with 16 cores):
#   BIGGRASP      the command                          (default: biggrasp, else python3 -m biggrasp.cli)
#   WORK          state folder                         (/tmp/biggrasp-gpu)
#   DEVICE        cuda or cpu                          (cuda)
#   WORKERS       generation processes                 (16)
#   SCENES        s1 scenes to plan (the limit decides how many are made)  (20000)
#   SHARD         scenes per shard                     (16)
#   GEN_LIMIT     generate's --time-limit, s           (480)
#   SEED          seed of scene 0 and of training      (0)
#   EPOCHS        training epochs (fixed for the run)  (100)
#   BATCH         scenes per step                      (80, the paper's)
#   TRAIN_LIMIT   train's --time-limit, s              (480)
#   VAL_EVERY     validate every N steps               (200)
#   S2_SCENES, S3_SCENES  test scenes of s2 and s3; 0 skips one (16 each; see also S1_TEST_SCENES)
#   EVAL_LIMIT    generate's --time-limit for each of them, s  (150)
#   EVAL_SHARD    their scenes per shard (a worker each)  (4)
#   TEST_SEED     seed of the s1 / s2 / s3 test scenes (1000000000: never a training seed)
#   CONFIG        a PipelineConfig for s1 instead of --scenario s1 (the dry run's small scenes)
#   EVAL_CONFIG   a PipelineConfig for s2 and s3 instead of their scenarios
#   NETWORK       a BigNetConfig file (the dry run's narrow network; default: the paper's)
#   SETTLE        physx or none                        (physx)
#   GRIPPER       the gripper the network learns (train, evaluate, export)  (chameleon_dhef)
#   GRIPPERS      generate's --grippers: every gripper labelling the s1 scenes  ($GRIPPER)
#   LAYOUT        stacked (the scenario's clutter) or isolated (every object on the free table: the paper's
#                 BIG-Net I data)  (stacked)
#   S1            the s1 dataset folder                ($WORK/s1)
#   RUN           the training run folder              ($WORK/run for chameleon_dhef, else $WORK/run-$GRIPPER)
#   CHECKPOINT    what evaluate measures               ($RUN; e.g. a shipped core/models/NAME.safetensors)
#   TAG           suffix of the files a stage writes in $WORK and $OUT  (empty for chameleon_dhef, else -$GRIPPER)
#   S1_TEST_SCENES  stacked s1 test scenes from TEST_SEED, evaluated like s2 / s3; 0 skips them  (0)
#   OBJECTS       generate's --objects (builtin, household, adversarial or a mesh folder; household and
#                 adversarial read $BIGGRASP_MESH_ROOT)  (the scenario's: builtin)
#   EXPORT_DIR    where export writes the model        (core/models of this checkout: the shipped models)
set -euo pipefail

stage="${1:-}"
WORK="${WORK:-/tmp/biggrasp-gpu}"
DEVICE="${DEVICE:-cuda}"
WORKERS="${WORKERS:-16}"
SCENES="${SCENES:-20000}"
SHARD="${SHARD:-16}"
GEN_LIMIT="${GEN_LIMIT:-480}"
SEED="${SEED:-0}"
EPOCHS="${EPOCHS:-100}"
BATCH="${BATCH:-80}"
TRAIN_LIMIT="${TRAIN_LIMIT:-480}"
VAL_EVERY="${VAL_EVERY:-200}"
S2_SCENES="${S2_SCENES:-16}"
S3_SCENES="${S3_SCENES:-16}"
EVAL_LIMIT="${EVAL_LIMIT:-150}"
EVAL_SHARD="${EVAL_SHARD:-4}"
TEST_SEED="${TEST_SEED:-1000000000}"
SETTLE="${SETTLE:-physx}"
GRIPPER="${GRIPPER:-chameleon_dhef}"
GRIPPERS="${GRIPPERS:-$GRIPPER}"
LAYOUT="${LAYOUT:-stacked}"
S1_TEST_SCENES="${S1_TEST_SCENES:-0}"
OBJECT_SET=()
[[ -n "${OBJECTS:-}" ]] && OBJECT_SET=(--objects "$OBJECTS")
export NCCL_NVLS_ENABLE=0 TORCH_SYMM_MEM_DISABLE_MULTICAST=1 NVSHMEM_DISABLE_NVLS=1  # NVLink multicast stays off
export PYTHONUNBUFFERED=1

if [[ -z "${BIGGRASP:-}" ]]; then
    if command -v biggrasp >/dev/null 2>&1; then BIGGRASP=biggrasp; else BIGGRASP="python3 -m biggrasp.cli"; fi
fi
read -r -a BG <<<"$BIGGRASP"

S1="${S1:-$WORK/s1}" S1T="$WORK/s1-test" S2="$WORK/s2" S3="$WORK/s3"
suffix="-$GRIPPER"  # of another gripper's run and files; the chameleon's keep the names they had
[[ "$GRIPPER" == chameleon_dhef ]] && suffix=""
RUN="${RUN:-$WORK/run$suffix}" TAG="${TAG:-$suffix}"
CHECKPOINT="${CHECKPOINT:-$RUN}"
case "$LAYOUT" in stacked|isolated) ;; *) echo "LAYOUT must be stacked or isolated, not '$LAYOUT'" >&2; exit 2 ;; esac
mkdir -p "$WORK"

keep() {  # copy files worth keeping to $OUT (when set)
    if [[ -n "${OUT:-}" ]]; then cp -f "$@" "$OUT"/ 2>/dev/null || true; fi
}

labelled_by() {  # true when dataset folder $1 holds labels of gripper $2
    [[ -f "$1/dataset.json" ]] && python3 -c "import json, sys; sys.exit(0 if sys.argv[2] in json.load(open(sys.argv[1]))['grippers'] else 1)" "$1/dataset.json" "$2"
}

log() { printf '[gpu_pipeline %s] %s\n' "$(date -u +%H:%M:%S)" "$*" >&2; }

isolated_config() {  # $CONFIG (or scenario s1) with every object on the free table, as a PipelineConfig file
    python3 - "${CONFIG:-}" "$WORK/isolated.json" <<'EOF'
import json, sys
from biggrasp.pipeline import PipelineConfig
base = PipelineConfig.from_file(sys.argv[1]) if sys.argv[1] else PipelineConfig.for_scenario("s1")
data = base.model_dump(mode="json")
data["clutter"]["first_layer_fraction"] = 1.0
open(sys.argv[2], "w").write(json.dumps(data))
EOF
    echo "$WORK/isolated.json"
}

do_generate() {
    local scenario=(--scenario s1)
    [[ -n "${CONFIG:-}" ]] && scenario=(--config "$CONFIG")
    [[ "$LAYOUT" == isolated ]] && scenario=(--config "$(isolated_config)")
    log "generate: up to $SCENES $LAYOUT s1 scenes labelled by $GRIPPERS in $S1, --time-limit $GEN_LIMIT"
    "${BG[@]}" generate --out "$S1" --scenes "$SCENES" --grippers "$GRIPPERS" "${scenario[@]}" "${OBJECT_SET[@]}" --settle "$SETTLE" --seed "$SEED" \
        --device "$DEVICE" --workers "$WORKERS" --shard-size "$SHARD" --time-limit "$GEN_LIMIT" | tee "$WORK/generate.txt"
    "${BG[@]}" dataset info "$S1" --json >"$WORK/$(basename "$S1")-info.json" 2>/dev/null || true
    keep "$WORK/generate.txt" "$WORK/$(basename "$S1")-info.json"
}

do_train() {
    local network=()
    [[ -n "${NETWORK:-}" ]] && network=(--network "$NETWORK")
    log "train: $EPOCHS epochs of batch $BATCH on $S1, --preload device, --time-limit $TRAIN_LIMIT"
    "${BG[@]}" train --data "$S1" --gripper "$GRIPPER" --out "$RUN" --epochs "$EPOCHS" --batch "$BATCH" --seed "$SEED" \
        --device "$DEVICE" --preload device --workers 8 --val-every "$VAL_EVERY" --time-limit "$TRAIN_LIMIT" "${network[@]}" --json \
        >"$WORK/train$TAG.json.out"
    python3 - "$WORK/train$TAG.json.out" <<'EOF'
import json, sys
s = json.loads(open(sys.argv[1]).read().strip().splitlines()[-1])
v = s.get("validation") or {}
state = "stopped early (run the train stage again)" if s.get("stopped_early") else ("already finished" if s.get("already_finished") else "finished")
print(f"train: {state}: step {s.get('step', s['steps'])} of {s['steps']}, {s.get('images_per_s', 0):.1f} images/s, "
      f"data wait {100 * s.get('data_wait_share', 0):.1f} %, validation {v.get('errors')}, training means {s.get('baseline_errors')}, preload {s.get('preload')}")
EOF
    keep "$WORK/train$TAG.json.out"
}

do_evaluate() {
    local n scen dir
    for scen in s1 s2 s3; do
        case "$scen" in s1) n="$S1_TEST_SCENES" dir="$S1T" ;; s2) n="$S2_SCENES" dir="$S2" ;; s3) n="$S3_SCENES" dir="$S3" ;; esac
        [[ "$n" -gt 0 ]] || continue
        local scenario=(--scenario "$scen")
        [[ -n "${EVAL_CONFIG:-}" ]] && scenario=(--config "$EVAL_CONFIG")
        [[ "$scen" == s1 && -n "${CONFIG:-}" ]] && scenario=(--config "$CONFIG")
        local append=()  # a test set made for another gripper gets this one's labels of the same scenes
        [[ -f "$dir/dataset.json" ]] && ! labelled_by "$dir" "$GRIPPER" && append=(--append-gripper)
        log "evaluate: $n $scen test scenes (seeds from $TEST_SEED), --time-limit $EVAL_LIMIT"
        "${BG[@]}" generate --out "$dir" --scenes "$n" --grippers "$GRIPPER" "${scenario[@]}" "${OBJECT_SET[@]}" --settle "$SETTLE" --seed "$TEST_SEED" \
            --device "$DEVICE" --workers "$WORKERS" --shard-size "$EVAL_SHARD" --time-limit "$EVAL_LIMIT" "${append[@]}"
    done
    if labelled_by "$S1" "$GRIPPER"; then
        log "evaluate: $CHECKPOINT on the s1 held-out scenes of $S1"
        "${BG[@]}" evaluate --data "$S1" --checkpoint "$CHECKPOINT" --split test --device "$DEVICE" --batch 16 --png "$WORK/fig8-s1$TAG.png" --record "$WORK/evaluate-s1$TAG.mcap" --json >"$WORK/evaluate-s1$TAG.json"
        show_errors "$WORK/evaluate-s1$TAG.json"
    fi
    local others=()
    [[ "$S1_TEST_SCENES" -gt 0 ]] && labelled_by "$S1T" "$GRIPPER" && others+=(--data "$S1T")
    [[ "$S2_SCENES" -gt 0 ]] && labelled_by "$S2" "$GRIPPER" && others+=(--data "$S2")
    [[ "$S3_SCENES" -gt 0 ]] && labelled_by "$S3" "$GRIPPER" && others+=(--data "$S3")
    if [[ ${#others[@]} -gt 0 ]]; then
        log "evaluate: every scene of ${others[*]}"
        "${BG[@]}" evaluate "${others[@]}" --checkpoint "$CHECKPOINT" --split all --device "$DEVICE" --batch 4 --record "$WORK/evaluate-tests$TAG.mcap" --json >"$WORK/evaluate-tests$TAG.json"
        show_errors "$WORK/evaluate-tests$TAG.json"
    fi
    keep "$WORK"/evaluate-*"$TAG".json "$WORK/fig8-s1$TAG.png"
}

show_errors() {  # one line per dataset: its scenario, scenes, and this model's errors beside the paper's BIG-Net I
    # (a network trained on isolated objects: LAYOUT=isolated) or BIG-Net II (stacked)
    local row="BIG-Net II"
    [[ "$LAYOUT" == isolated ]] && row="BIG-Net I"
    python3 - "$1" "$row" <<'EOF'
import json, sys
r = json.loads(open(sys.argv[1]).read().strip().splitlines()[-1])
for d in r["datasets"]:
    paper = r["paper_table_ii"][sys.argv[2]].get(d["scenario"] or "", {})
    base = d.get("baseline_errors") or {}
    print(f"evaluate: {d['data']} ({d['scenario'] or 'custom'}, {d['split']}, {d['scenes']} scenes, {d['pixels']:,} px): "
          + ", ".join(f"{k} {v:.4g} (paper {paper.get(k, '-')}, training means {base.get(k, float('nan')):.4g})" for k, v in d["errors"].items()))
EOF
}

do_export() {
    local data=(--data "$S1")
    local d
    for d in "$S1T" "$S2" "$S3"; do labelled_by "$d" "$GRIPPER" && data+=(--data "$d"); done
    local dir="${EXPORT_DIR:-$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)/core/models}"
    log "export: $RUN as the shipped $GRIPPER model (float16) in $dir, measured on ${data[*]}"
    "${BG[@]}" export-model "$RUN" --out "$dir" "${data[@]}" --scenes 64 --device "$DEVICE" --card-md "$WORK/model-card$TAG.md" --json >"$WORK/card$TAG.json.out"
    keep "$dir/$GRIPPER.safetensors" "$dir/$GRIPPER.json" "$dir/$GRIPPER.card.json" "$WORK/model-card$TAG.md"
    log "export: $(ls -l "$dir/$GRIPPER.safetensors")"
}

case "$stage" in
    generate) do_generate ;;
    train) do_train ;;
    evaluate) do_evaluate ;;
    export) do_export ;;
    all) do_generate; do_train; do_evaluate; do_export ;;
    *) sed -n '2,/^set -euo pipefail/p' "$0" | sed '$d' >&2; exit 2 ;;
esac
