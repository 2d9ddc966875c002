#!/usr/bin/env bash
# The GPU machine's pipeline: BIG-Net trained on chameleon-labelled settled scenes, evaluated, exported.
#
# Each stage is one command that ends inside a bounded call (the limits below leave about a minute of the
# 10-minute budget for start-up and writing); run them in order, each as its own call. State lives in $WORK
# (default /tmp/biggrasp-gpu), which must survive between the calls (back-to-back calls on one machine); the
# files worth keeping are copied to $OUT when it is set (the stage's JSON summaries, the model and its card).
#
#   scripts/gpu_pipeline.sh generate   settled s1 scenes for --time-limit $GEN_LIMIT s (whole shards; again: more)
#   scripts/gpu_pipeline.sh train      train --preload device --time-limit $TRAIN_LIMIT (again: resumes, until done)
#   scripts/gpu_pipeline.sh evaluate   small s2 and s3 test sets (other seeds), then eq. 25 errors on s1's held-out
#                                      scenes and on s2 / s3, beside the paper's Table II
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
#   S2_SCENES, S3_SCENES  test scenes of s2 and s3; 0 skips one (16 each)
#   EVAL_LIMIT    generate's --time-limit for each of them, s  (150)
#   TEST_SEED     seed of the s2 / s3 test scenes      (1000000000: never a training seed)
#   CONFIG        a PipelineConfig for s1 instead of --scenario s1 (the dry run's small scenes)
#   EVAL_CONFIG   a PipelineConfig for s2 and s3 instead of their scenarios
#   NETWORK       a BigNetConfig file (the dry run's narrow network; default: the paper's)
#   SETTLE        physx or none                        (physx)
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
TEST_SEED="${TEST_SEED:-1000000000}"
SETTLE="${SETTLE:-physx}"
GRIPPER=chameleon_dhef
OBJECT_SET=()
[[ -n "${OBJECTS:-}" ]] && OBJECT_SET=(--objects "$OBJECTS")
export NCCL_NVLS_ENABLE=0 TORCH_SYMM_MEM_DISABLE_MULTICAST=1 NVSHMEM_DISABLE_NVLS=1  # NVLink multicast stays off
export PYTHONUNBUFFERED=1

if [[ -z "${BIGGRASP:-}" ]]; then
    if command -v biggrasp >/dev/null 2>&1; then BIGGRASP=biggrasp; else BIGGRASP="python3 -m biggrasp.cli"; fi
fi
read -r -a BG <<<"$BIGGRASP"

S1="$WORK/s1" S2="$WORK/s2" S3="$WORK/s3" RUN="$WORK/run"
mkdir -p "$WORK"

keep() {  # copy files worth keeping to $OUT (when set)
    if [[ -n "${OUT:-}" ]]; then cp -f "$@" "$OUT"/ 2>/dev/null || true; fi
}

log() { printf '[gpu_pipeline %s] %s\n' "$(date -u +%H:%M:%S)" "$*" >&2; }

do_generate() {
    local scenario=(--scenario s1)
    [[ -n "${CONFIG:-}" ]] && scenario=(--config "$CONFIG")
    log "generate: up to $SCENES s1 scenes, --time-limit $GEN_LIMIT"
    "${BG[@]}" generate --out "$S1" --scenes "$SCENES" --grippers "$GRIPPER" "${scenario[@]}" "${OBJECT_SET[@]}" --settle "$SETTLE" --seed "$SEED" \
        --device "$DEVICE" --workers "$WORKERS" --shard-size "$SHARD" --time-limit "$GEN_LIMIT" | tee "$WORK/generate.txt"
    "${BG[@]}" dataset info "$S1" --json >"$WORK/s1-info.json" 2>/dev/null || true
    keep "$WORK/generate.txt" "$WORK/s1-info.json"
}

do_train() {
    local network=()
    [[ -n "${NETWORK:-}" ]] && network=(--network "$NETWORK")
    log "train: $EPOCHS epochs of batch $BATCH on $S1, --preload device, --time-limit $TRAIN_LIMIT"
    "${BG[@]}" train --data "$S1" --gripper "$GRIPPER" --out "$RUN" --epochs "$EPOCHS" --batch "$BATCH" --seed "$SEED" \
        --device "$DEVICE" --preload device --workers 8 --val-every "$VAL_EVERY" --time-limit "$TRAIN_LIMIT" "${network[@]}" --json \
        >"$WORK/train.json.out"
    python3 - "$WORK/train.json.out" <<'EOF'
import json, sys
s = json.loads(open(sys.argv[1]).read().strip().splitlines()[-1])
v = s.get("validation") or {}
state = "stopped early (run the train stage again)" if s.get("stopped_early") else ("already finished" if s.get("already_finished") else "finished")
print(f"train: {state}: step {s.get('step', s['steps'])} of {s['steps']}, {s.get('images_per_s', 0):.1f} images/s, "
      f"data wait {100 * s.get('data_wait_share', 0):.1f} %, validation {v.get('errors')}, training means {s.get('baseline_errors')}, preload {s.get('preload')}")
EOF
    keep "$WORK/train.json.out"
}

do_evaluate() {
    local n scen dir
    for scen in s2 s3; do
        if [[ "$scen" == s2 ]]; then n="$S2_SCENES" dir="$S2"; else n="$S3_SCENES" dir="$S3"; fi
        [[ "$n" -gt 0 ]] || continue
        local scenario=(--scenario "$scen")
        [[ -n "${EVAL_CONFIG:-}" ]] && scenario=(--config "$EVAL_CONFIG")
        log "evaluate: $n $scen test scenes (seeds from $TEST_SEED), --time-limit $EVAL_LIMIT"
        "${BG[@]}" generate --out "$dir" --scenes "$n" --grippers "$GRIPPER" "${scenario[@]}" "${OBJECT_SET[@]}" --settle "$SETTLE" --seed "$TEST_SEED" \
            --device "$DEVICE" --workers "$WORKERS" --shard-size 4 --time-limit "$EVAL_LIMIT"
    done
    log "evaluate: s1 held-out scenes of the run's split"
    "${BG[@]}" evaluate --data "$S1" --checkpoint "$RUN" --split test --device "$DEVICE" --batch 16 --png "$WORK/fig8-s1.png" --json >"$WORK/evaluate-s1.json"
    show_errors "$WORK/evaluate-s1.json"
    local others=()
    [[ "$S2_SCENES" -gt 0 && -f "$S2/dataset.json" ]] && others+=(--data "$S2")
    [[ "$S3_SCENES" -gt 0 && -f "$S3/dataset.json" ]] && others+=(--data "$S3")
    if [[ ${#others[@]} -gt 0 ]]; then
        log "evaluate: every scene of ${others[*]}"
        "${BG[@]}" evaluate "${others[@]}" --checkpoint "$RUN" --split all --device "$DEVICE" --batch 4 --json >"$WORK/evaluate-s2s3.json"
        show_errors "$WORK/evaluate-s2s3.json"
    fi
    keep "$WORK"/evaluate-*.json "$WORK/fig8-s1.png"
}

show_errors() {  # one line per dataset: its scenario, scenes, and this model's errors beside the paper's BIG-Net II
    python3 - "$1" <<'EOF'
import json, sys
r = json.loads(open(sys.argv[1]).read().strip().splitlines()[-1])
for d in r["datasets"]:
    paper = r["paper_table_ii"]["BIG-Net II"].get(d["scenario"] or "", {})
    base = d.get("baseline_errors") or {}
    print(f"evaluate: {d['data']} ({d['scenario'] or 'custom'}, {d['split']}, {d['scenes']} scenes, {d['pixels']:,} px): "
          + ", ".join(f"{k} {v:.4g} (paper {paper.get(k, '-')}, training means {base.get(k, float('nan')):.4g})" for k, v in d["errors"].items()))
EOF
}

do_export() {
    local data=(--data "$S1")
    [[ -f "$S2/dataset.json" ]] && data+=(--data "$S2")
    [[ -f "$S3/dataset.json" ]] && data+=(--data "$S3")
    local dir="${EXPORT_DIR:-$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)/core/models}"
    log "export: $RUN as the shipped $GRIPPER model (float16) in $dir, measured on ${data[*]}"
    "${BG[@]}" export-model "$RUN" --out "$dir" "${data[@]}" --scenes 64 --device "$DEVICE" --card-md "$WORK/model-card.md" --json >"$WORK/card.json.out"
    keep "$dir/$GRIPPER.safetensors" "$dir/$GRIPPER.json" "$dir/$GRIPPER.card.json" "$WORK/model-card.md"
    log "export: $(ls -l "$dir/$GRIPPER.safetensors")"
}

case "$stage" in
    generate) do_generate ;;
    train) do_train ;;
    evaluate) do_evaluate ;;
    export) do_export ;;
    all) do_generate; do_train; do_evaluate; do_export ;;
    *) sed -n '2,40p' "$0" >&2; exit 2 ;;
esac
