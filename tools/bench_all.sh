#!/bin/bash
# Every benchmark behind the closing notes, in one go (~15 min on 2 cores).
# tools/bench_all.sh [OUT]   (needs: cargo build --release; pip install -r tools/requirements-bench.txt onnxruntime==1.31.1)
cd "$(dirname "$0")/.."
B="${1:-bench_out/all}"; mkdir -p "$B"
S=./target/release/sim
ORT="${CLEANBOT_ONNXRUNTIME:-$(python3 -c "import onnxruntime,os,glob;print(glob.glob(os.path.join(os.path.dirname(onnxruntime.__file__),'capi','libonnxruntime.so*'))[0])" 2>/dev/null)}"
$S bench physics --out $B/physics > $B/physics.txt 2>&1
$S bench render --out $B/render > $B/render.txt 2>&1
$S bench slic --out $B/slic > $B/slic.txt 2>&1
$S bench navigator --out $B/navigator > $B/navigator.txt 2>&1
$S bench models --out $B/models_tract > $B/models_tract.txt 2>&1
$S bench models --onnxruntime $ORT --threads 1 --out $B/models_ort1 > $B/models_ort1.txt 2>&1
$S bench models --onnxruntime $ORT --threads 2 --out $B/models_ort2 > $B/models_ort2.txt 2>&1
$S bench closed --out $B/closed > $B/closed.txt 2>&1
$S bench closed --learned --out $B/closed_learned > $B/closed_learned.txt 2>&1
$S bench closed --learned --onnxruntime $ORT --out $B/closed_learned_ort > $B/closed_learned_ort.txt 2>&1
rm -rf "$B"/dataset_320
/usr/bin/time -v $S dataset assets/datasets/bench_320.toml --out "$B"/dataset_320 > $B/dataset.txt 2>&1
rm -rf "$B"/dataset_320
/usr/bin/time -v $S run scenarios/office_sweep.toml --out $B/office_10min > $B/office_10min.txt 2>&1
# The flat sweep with a one-hour limit, written outside scenarios/ (world path made absolute).
sed "s/time_limit_secs = 1200/time_limit_secs = 3600/; s/^name = .*/name = \"flat_soak_1h\"/; s|\"\\.\\./worlds/|\"$PWD/worlds/|" scenarios/flat_sweep.toml > $B/soak_1h.toml
/usr/bin/time -v $S run $B/soak_1h.toml --out $B/soak_1h > $B/soak_1h.txt 2>&1
/usr/bin/time -v $S run --out $B/default > $B/default.txt 2>&1
echo done > $B/DONE
