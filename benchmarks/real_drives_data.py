"""Lay out the real labelled drives of ``rancheng/mini_kitti_dataset`` for ``benchmark --real``.

    .venv/bin/python benchmarks/real_drives_data.py --repo MIRROR.git --out runs/mini-kitti

``MIRROR.git``: a bare clone of https://github.com/rancheng/mini_kitti_dataset (about 530 MB;
``git clone --bare``). For each of the labelled SemanticKITTI sequences 00-10 it writes
``OUT/sequences/SS/{velodyne,labels,poses.txt,times.txt,calib.txt}`` from the repository's
``dataset/sequences/SS`` (read with ``git show``, nothing checked out), and adds to
``calib.txt`` the Velodyne -> camera ``Tr`` line its files lack: KITTI odometry has one for
00-02, one for 03 and one for 04-12, taken from the calib files in ``../shared/data``
(``semantickitti-01-labelled`` for 00-02, ``semantickitti-mini-sample`` 03 and 04). The scans
are KITTI's (CC BY-NC-SA 3.0) and SemanticKITTI's (CC BY-NC-SA 4.0): never commit them.
"""

from __future__ import annotations

import argparse
import subprocess
from pathlib import Path

SHARED = Path(__file__).resolve().parents[2] / "shared" / "data"
TR_SOURCE = {  # sequence -> the calib.txt whose Tr it shares
    **{f"{s:02d}": SHARED / "semantickitti-01-labelled/sequences/01/calib.txt" for s in (0, 1, 2)},
    "03": SHARED / "semantickitti-mini-sample/sequences/03/calib.txt",
    **{
        f"{s:02d}": SHARED / "semantickitti-mini-sample/sequences/04/calib.txt"
        for s in range(4, 13)
    },
}


def git(repo: Path, *args: str) -> bytes:
    return subprocess.run(["git", "-C", str(repo), *args], check=True, capture_output=True).stdout


def tr_line(calib: Path) -> str:
    lines = [x for x in calib.read_text().splitlines() if x.startswith("Tr:")]
    if not lines:
        raise SystemExit(f"{calib}: no Tr line")
    return lines[0]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repo", type=Path, required=True, help="bare clone of the repository")
    parser.add_argument("--out", type=Path, required=True, help="the dataset root to write")
    parser.add_argument("--commit", default="HEAD", help="the repository's commit to read")
    args = parser.parse_args()
    commit = git(args.repo, "rev-parse", args.commit).decode().strip()
    files = git(args.repo, "ls-tree", "-r", "--name-only", commit).decode().splitlines()
    wanted = ("velodyne/", "labels/", "poses.txt", "times.txt", "calib.txt")
    for seq in sorted(TR_SOURCE):
        prefix = f"dataset/sequences/{seq}/"
        mine = [f for f in files if f.startswith(prefix) and f[len(prefix) :].startswith(wanted)]
        if not mine:
            continue
        target = args.out / "sequences" / seq
        for name in mine:
            dest = target / name[len(prefix) :]
            dest.parent.mkdir(parents=True, exist_ok=True)
            data = git(args.repo, "show", f"{commit}:{name}")
            if dest.name == "calib.txt":
                text = data.decode().rstrip("\n").splitlines()
                text = [x for x in text if not x.startswith("Tr:")] + [tr_line(TR_SOURCE[seq])]
                data = ("\n".join(text) + "\n").encode()
            dest.write_bytes(data)
        scans = len(list((target / "velodyne").glob("*.bin")))
        poses = len((target / "poses.txt").read_text().splitlines())
        print(f"{seq}: {scans} scans, {poses} poses")
    print(f"commit {commit}")


if __name__ == "__main__":
    main()
