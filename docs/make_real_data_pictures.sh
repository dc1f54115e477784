#!/usr/bin/env bash
# The pictures of docs/real-data.md, made from the real data beside the repository
# (../shared/data: two RELLIS-3D frames, ten KITTI scans) with the commands a reader runs.
#
#   bash docs/make_real_data_pictures.sh [WORK_DIR]      # from the repository root
#
# WORK_DIR (default runs/real-data) receives every command's output; the pictures are copied,
# reduced to a 256-colour palette (each under 300 KB), into docs/images/real_*.png.
# TERRACLD (default .venv/bin/terracld) and PYTHON (default .venv/bin/python) can be set to
# another installation. About ten minutes on a 2-core CPU, most of it simulating and training
# the small model of the last picture.
set -euo pipefail

WORK=${1:-runs/real-data}
DATA=${DATA:-../shared/data}
TERRACLD=${TERRACLD:-.venv/bin/terracld}
PYTHON=${PYTHON:-.venv/bin/python}
RELLIS=$DATA/rellis3d-examples
KITTI=$DATA/kitti-odometry-00
IMAGES=docs/images
mkdir -p "$WORK" "$IMAGES"

shrink() {  # shrink SRC DEST: a palette PNG of the picture, for the docs
    "$PYTHON" - "$1" "$2" <<'EOF'
import sys
from PIL import Image

src, dest = sys.argv[1:]
Image.open(src).convert("RGB").quantize(256).save(dest, optimize=True)
print(f"{dest}: {Image.open(dest).size[0]}x{Image.open(dest).size[1]}")
EOF
}

# 1. What the readers see.
$TERRACLD info "$RELLIS" --per-frame
$TERRACLD info "$KITTI" --config configs/kitti.yaml

# 2. F_t of the RELLIS-3D frames (one scan each, no poses: the Warthog's defaults), the full
#    model and S-BEV (docs/terrain.md shows all four).
$TERRACLD build-maps "$RELLIS" --seq 00000 --frames all --out "$WORK/rellis-maps" --png -q
$TERRACLD build-maps "$RELLIS" --seq 00000 --frames all --out "$WORK/rellis-sbev" --png -q \
    --kind s_bev
for f in 000001 000104; do
    shrink "$WORK/rellis-maps/png/F_$f.png" "$IMAGES/rellis3d_00000_${f}_full.png"
    shrink "$WORK/rellis-sbev/png/F_$f.png" "$IMAGES/rellis3d_00000_${f}_s_bev.png"
done

# 3. The ground truth of the two RELLIS-3D frames (single scans, no poses).
$TERRACLD ground-truth "$RELLIS" --seq 00000 --out "$WORK/rellis-gt" --png-every 1 -q
shrink "$WORK/rellis-gt/png/GT_000001.png" "$IMAGES/real_rellis_GT_000001.png"
shrink "$WORK/rellis-gt/png/GT_000104.png" "$IMAGES/real_rellis_GT_000104.png"

# 4. F_t of the KITTI street after all ten scans, with the KITTI car's preset.
$TERRACLD build-maps "$KITTI" --seq 00 --frames 9 --out "$WORK/kitti-maps" --png -q \
    --config configs/kitti.yaml
shrink "$WORK/kitti-maps/png/F_000009.png" "$IMAGES/real_kitti_F_000009.png"

# 5. The positive cells of the KITTI drive (the wheels' tracks over all ten poses), drawn over
#    the predicted elevation of the F_t above.
$TERRACLD label "$KITTI" --seq 00 --frames 9 --maps "$WORK/kitti-maps" --out "$WORK/kitti-labels" \
    --config configs/kitti.yaml --png-every 1 -q
shrink "$WORK/kitti-labels/png/G_000009.png" "$IMAGES/real_kitti_G_000009.png"

# 6. A streamed prediction on the KITTI scans by a model trained on a small simulated meadow
#    (80 scans, 6 epochs, 2 transformer blocks: a quick model, not the paper's settings), which
#    has never seen a street: qualitative only.
if [ ! -f "$WORK/sim/00000/poses.txt" ]; then
    $TERRACLD simulate --world meadow --seed 0 --frames 80 --sequences 1 --columns 1024 \
        --out "$WORK/sim" --quiet
fi
$TERRACLD train "$WORK/sim" --seq 00000 --out "$WORK/sim-model" --epochs 6 --quiet \
    --set learning.key_frames=12 --set learning.windows_per_frame=4 --set learning.queue=2048 \
    --set learning.warmup_epochs=2 --set model.depth=2
$TERRACLD stream "$KITTI" --seq 00 --model "$WORK/sim-model/model.pt" --out "$WORK/kitti-stream" \
    --config configs/kitti.yaml --png-every 9 --global-map --quiet
shrink "$WORK/kitti-stream/png/map_000009.png" "$IMAGES/real_kitti_stream_000009.png"
shrink "$WORK/kitti-stream/global_map.png" "$IMAGES/real_kitti_stream_global.png"

ls -l "$IMAGES"/real_*.png
