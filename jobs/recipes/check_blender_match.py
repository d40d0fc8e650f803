#!/usr/bin/env python3
"""Check that Blender (Cycles, through blender_principled_volume.py) renders a
volstyle result VDB like volstyle does. Not part of CI (Blender is not a CI
dependency and takes minutes on two cores).

    python3 jobs/recipes/check_blender_match.py [--volstyle build/cli/volstyle] [--work /tmp/volstyle_blender_check]
        [--samples 64,256] [--resolution 128] [--case stylized|env|both]

What it does, in --work:
  1. `volstyle demo` + `volstyle run jobs/examples/stylize_cloud.json`: a stylized
     cloud with non-trivial albedo and emission (stylized/volume.vdb);
  2. `vdb_print -l` on that VDB (the documented grids);
  3. a volstyle *render* job of that VDB read back through its documented grids
     (albedo_grid "albedo", emission_grid "emission") from one of the example's
     views; many light directions so volstyle's in-scatter field is converged;
  4. the same view in Blender with blender_principled_volume.py at each sample
     count (plus a second seed at the first count, to measure the noise itself);
  5. prints, over the pixels the volume covers (volstyle alpha > 0.01): the
     relative RMS difference, the noise of one Blender render at that count
     (from the two seeds), the per-channel mean ratio Blender/volstyle, and the
     systematic part left after removing the 1/N noise (from two counts).

Case "stylized": constant sky + the example's sun (as in the job). Case "env":
the same volume under tests/data/rooftop_small.hdr rotated 30 degrees, Y up
(checks the map orientation, rotation and HDR decoding).
Only the Python standard library, `oiiotool` (Debian openimageio-tools) and `vdb_print`
(libopenvdb-tools) are used.
"""

import argparse
import json
import math
import os
import subprocess
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
REPO = os.path.dirname(os.path.dirname(HERE))


def run(cmd, quiet=False, **kw):
    if not quiet:
        print("+ " + " ".join(cmd), flush=True)
    t = time.time()
    r = subprocess.run(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, **kw)
    if r.returncode != 0:
        sys.stdout.write(r.stdout[-4000:])
        raise SystemExit(f"command failed with exit code {r.returncode}: {' '.join(cmd)}")
    return r.stdout, time.time() - t


# --- cameras: the same look-at construction as engine/scene/camera.cpp ---------
def sub(a, b): return [a[i] - b[i] for i in range(3)]
def cross(a, b): return [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
def norm(a):
    n = math.sqrt(sum(x * x for x in a))
    return [x / n for x in a]


def camera_to_world(position, look_at, up):
    back = norm(sub(position, look_at))
    right = norm(cross(up, back))
    true_up = cross(back, right)
    # row-major, columns = camera axes in world space
    return [right[0], true_up[0], back[0], position[0],
            right[1], true_up[1], back[1], position[1],
            right[2], true_up[2], back[2], position[2],
            0.0, 0.0, 0.0, 1.0]


# --- images: EXR pixels through `oiiotool --dumpdata` --------------------------
def read_rgba(exr):
    """(rgb list, alpha list, width, height), rows top first."""
    info, _ = run(["oiiotool", "--info", "-v", exr], quiet=True)
    channels = next(l.split(":", 1)[1].strip() for l in info.splitlines() if "channel list" in l)
    assert channels.replace(" ", "") == "R,G,B,A", f"{exr}: expected channels R, G, B, A, found {channels}"
    out, _ = run(["oiiotool", "--dumpdata", exr], quiet=True)
    px = {}
    w = h = 0
    for line in out.splitlines():
        line = line.strip()
        if not line.startswith("Pixel ("):
            continue
        head, vals = line.split("):")
        x, y = (int(v) for v in head[len("Pixel ("):].split(","))
        px[(x, y)] = [float(v) for v in vals.split()]
        w, h = max(w, x + 1), max(h, y + 1)
    rgb, alpha = [], []
    for y in range(h):
        for x in range(w):
            r, g, b, a = px[(x, y)]
            rgb += [r, g, b]
            alpha.append(a)
    return rgb, alpha, w, h


def stats(ref, img, mask):
    num = den = 0.0
    sums_r, sums_i = [0.0] * 3, [0.0] * 3
    for p, m in enumerate(mask):
        if not m:
            continue
        for c in range(3):
            a, b = ref[p * 3 + c], img[p * 3 + c]
            num += (b - a) ** 2
            den += a * a
            sums_r[c] += a
            sums_i[c] += b
    return math.sqrt(num / den), [sums_i[c] / sums_r[c] for c in range(3)]


def systematic_part(n1, e1, n2, e2):
    """The RMS left after removing 1/N noise, from the RMS e1, e2 at n1 < n2 samples (None: none measurable)."""
    c = (e1 * e1 - e2 * e2) / (1.0 / n1 - 1.0 / n2)
    bias2 = e2 * e2 - c / n2
    return math.sqrt(bias2) if bias2 >= 0 else None


def sun_and_sky_args(lighting):
    """The recipe's --constant / --sun arguments for a job's constant sky and directional lights."""
    out = ["--constant", ",".join(map(str, lighting["constant_radiance"]))]
    for d in lighting.get("directional", []):
        out += ["--sun", ",".join(map(str, d["direction"] + d["irradiance"]))]
    return out


def common_arguments(description, work):
    """The arguments both Blender checks take: --volstyle, --blender, --work (default `work`)."""
    ap = argparse.ArgumentParser(description=description)
    ap.add_argument("--volstyle", default=os.path.join(REPO, "build", "cli", "volstyle"))
    ap.add_argument("--blender", default="blender")
    ap.add_argument("--work", default=work)
    return ap


# --- the check ---------------------------------------------------------------
def main():
    ap = common_arguments(__doc__.split("\n")[0], "/tmp/volstyle_blender_check")
    ap.add_argument("--samples", default="64,256", help="comma-separated Cycles sample counts (ascending)")
    ap.add_argument("--resolution", type=int, default=128)
    ap.add_argument("--view", default="front", help="which view of the example job")
    ap.add_argument("--light-directions", type=int, default=4096, help="volstyle in-scatter directions")
    ap.add_argument("--steps-per-voxel", type=float, default=4.0)
    ap.add_argument("--case", choices=["stylized", "env", "both"], default="both")
    ap.add_argument("--reuse", action="store_true", help="keep an earlier stylized volume in --work")
    ap.add_argument("--threads", type=int, default=0)
    ap.add_argument("--blender-args", default="", help="extra recipe arguments, e.g. '--no-half-voxel-shift'")
    args = ap.parse_args()
    samples = [int(s) for s in args.samples.split(",")]
    args.volstyle = os.path.abspath(args.volstyle)
    work = os.path.abspath(args.work)
    os.makedirs(work, exist_ok=True)
    job_path = os.path.join(REPO, "jobs", "examples", "stylize_cloud.json")
    with open(job_path) as f:
        job = json.load(f)

    vdb = os.path.join(work, "stylized", "volume.vdb")
    if not (args.reuse and os.path.exists(vdb)):
        run([args.volstyle, "demo", "--job", job_path, "--base", work])
        run([args.volstyle, "run", job_path, "--base", work, "--out", os.path.join(work, "stylized"),
             "--progress", "none"], cwd=work)
    out, _ = run(["vdb_print", "-l", vdb])
    print("vdb_print -l " + vdb)
    for line in out.splitlines():
        if line.startswith(("Name:", "  Type:", "  Number of active voxels", "  Max value", "  Background")):
            print("    " + line.strip())

    view = next(v for v in job["views"] if v["name"] == args.view)
    cam = view["camera"]
    up = [0.0, 1.0, 0.0] if job["volume"].get("up_axis", "y") == "y" else [0.0, 0.0, 1.0]
    camera_json = {"camera_to_world": camera_to_world(cam["position"], cam["look_at"], cam.get("up", up)),
                   "fov_y_deg": cam["fov_y_deg"], "width": args.resolution, "height": args.resolution}
    cam_file = os.path.join(work, f"{args.view}_camera.json")
    with open(cam_file, "w") as f:
        json.dump(camera_json, f, indent=1)

    cases = ["stylized", "env"] if args.case == "both" else [args.case]
    hdr = os.path.join(REPO, "tests", "data", "rooftop_small.hdr")
    for case in cases:
        if case == "env" and not os.path.exists(hdr):
            print(f"case env: skipped, {hdr} not found")
            continue
        lighting = dict(job["lighting"])
        blender_light = []
        if case == "stylized":
            blender_light += sun_and_sky_args(lighting)
        else:
            lighting = {"environment": {"file": os.path.abspath(hdr), "intensity": 1.5, "rotation_deg": 30}}
            blender_light += ["--env", os.path.abspath(hdr), "--env-intensity", "1.5", "--env-rotation", "30"]
        lighting["light_directions"] = args.light_directions
        render_job = {
            "schema_version": "1.0", "job_id": f"blender_check_{case}", "task": "render",
            "volume": {"file": vdb, "up_axis": job["volume"].get("up_axis", "y"),
                       "albedo_grid": "albedo", "emission_grid": "emission"},
            "lighting": lighting,
            "views": [{"name": args.view, "camera": {"camera_to_world": camera_json["camera_to_world"],
                                                     "fov_y_deg": cam["fov_y_deg"],
                                                     "resolution": [args.resolution, args.resolution]}}],
            "render": {"steps_per_voxel": args.steps_per_voxel, "basis": "trilinear"},
            "outputs": {"directory": os.path.join(work, f"volstyle_{case}"), "renders": ["targets"],
                        "novel_views": {"count": 0}},
        }
        rj = os.path.join(work, f"render_{case}.json")
        with open(rj, "w") as f:
            json.dump(render_job, f, indent=1)
        ref_exr = os.path.join(work, f"volstyle_{case}", "views", f"{args.view}.exr")
        stamp = os.path.join(work, f"volstyle_{case}", "render_job.json")
        t_vs = 0.0
        same_job = os.path.exists(stamp) and open(stamp).read() == json.dumps(render_job, indent=1)
        if not (args.reuse and same_job and os.path.exists(ref_exr)):
            _, t_vs = run([args.volstyle, "run", rj, "--progress", "none"], cwd=work)
            with open(stamp, "w") as f:
                f.write(json.dumps(render_job, indent=1))
        ref, alpha, w, h = read_rgba(ref_exr)
        mask = [a > 0.01 for a in alpha]
        print(f"case {case}: volstyle render {w}x{h} in {t_vs:.1f} s, {sum(mask)} pixels with alpha > 0.01, "
              f"{args.light_directions} light directions, {args.steps_per_voxel} steps/voxel")

        renders = {}
        for n in samples:
            for seed in ([0, 1] if n == samples[0] else [0]):
                out_exr = os.path.join(work, f"blender_{case}_{n}spp_seed{seed}.exr")
                cmd = [args.blender, "--background", "--factory-startup", "--python",
                       os.path.join(HERE, "blender_principled_volume.py"), "--",
                       "--vdb", vdb, "--camera", cam_file, "--out", out_exr, "--up", render_job["volume"]["up_axis"],
                       "--samples", str(n), "--seed", str(seed), "--threads", str(args.threads)] + blender_light
                cmd += args.blender_args.split()
                _, t = run(cmd)
                img, _, bw, bh = read_rgba(out_exr)
                assert (bw, bh) == (w, h), "size mismatch"
                renders[(n, seed)] = img
                print(f"case {case}: blender {n} spp seed {seed} in {t:.1f} s")

        rows = []
        noise0 = None
        for n in samples:
            rel, ratio = stats(ref, renders[(n, 0)], mask)
            line = (f"RESULT case={case} samples={n} rel_rms={rel:.4f} "
                    f"mean_ratio_blender_over_volstyle=({ratio[0]:.4f}, {ratio[1]:.4f}, {ratio[2]:.4f})")
            if (n, 1) in renders:
                nrel, _ = stats(ref, renders[(n, 1)], mask)
                between, _ = stats(renders[(n, 1)], renders[(n, 0)], mask)
                noise0 = between / math.sqrt(2.0)
                line += f" rel_rms_seed1={nrel:.4f} noise_of_one_render={noise0:.4f}"
            rows.append((n, rel))
            print(line)
        if len(rows) >= 2:
            (n1, e1), (n2, e2) = rows[0], rows[-1]
            bias = systematic_part(n1, e1, n2, e2)
            print(f"RESULT case={case} rms_ratio_{n1}_over_{n2}={e1 / e2:.3f} (pure noise: {math.sqrt(n2 / n1):.3f}) "
                  f"systematic_part={bias or 0.0:.4f}{' (negative estimate: none measurable)' if bias is None else ''}")
            if noise0 is not None:
                print(f"RESULT case={case} predicted_noise_at_{n2}={noise0 * math.sqrt(n1 / n2):.4f} measured_rel_rms={e2:.4f}")


if __name__ == "__main__":
    main()
