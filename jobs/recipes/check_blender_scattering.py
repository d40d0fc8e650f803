#!/usr/bin/env python3
"""Check volstyle's light transport against Cycles with volume bounces: the
orders of multiple scattering (render.scattering "multiple") and the
Henyey-Greenstein phase (medium.anisotropy) on a stylized cloud, for several g.
Not part of CI (Blender is not a CI dependency; minutes on two cores).

    python3 jobs/recipes/check_blender_scattering.py [--volstyle build/cli/volstyle]
        [--work /tmp/volstyle_blender_scattering] [--anisotropy 0,0.5,0.8] [--samples 8,32]
        [--resolution 64] [--case transport|painted|both] [--scene cloud|smoke|both]
        [--painted-samples 8]

What it does, in --work, for each scene of the transport case:
  1. the volume: for "cloud", `volstyle demo` and the example stylize job
     (jobs/examples/stylize_cloud.json, single scattering, a few iterations): a
     cloud with non-trivial albedo and emission in stylized/volume.vdb, the
     grids the recipe wires; for "smoke", real smoke (OpenUSD's test plume,
     tests/data/usd_smoke_000002.vdb, density only) with density x 4 and a
     constant albedo (medium.albedo; the recipe's --albedo-constant);
  2. for each g: a volstyle render job of that VDB, front view, with
     render.scattering "multiple" and medium.anisotropy g; and, for g = 0, the
     same with "single" (what leaving the bounces out costs);
  3. the same view in Blender through blender_principled_volume.py with
     --scattering multiple (64 volume bounces, emission scattered too) and
     --anisotropy g, at each sample count, two seeds at the first;
  4. prints, over the pixels the volume covers (volstyle alpha > 0.01): volstyle
     vs Cycles relative RMS, Cycles' seed-to-seed relative RMS, the mean ratio
     Cycles / volstyle per channel and per 4x4 image block, the systematic part
     left after removing the 1/N noise (two sample counts), and whether volstyle is within 1.5x the
     seed-to-seed noise plus 1 % (the light-transport issue's acceptance).
Case "painted": the example stylize job as a TD runs it (render.scattering
auto), its result rendered in Cycles from the painted views (cameras.json,
--scattering as auto chose): the residual against the painting, weighted by
the painting's alpha as the job weighs it, beside volstyle's own (the issue's
acceptance: within 1.2x).
Uses check_blender_match.py's helpers (oiiotool for the pixels).
"""

import json
import math
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from check_blender_match import (HERE, REPO, camera_to_world, common_arguments, read_rgba, run,  # noqa: E402
                                 stats, sun_and_sky_args, systematic_part)


def main():
    ap = common_arguments(__doc__.split("\n")[0], "/tmp/volstyle_blender_scattering")
    ap.add_argument("--anisotropy", default="0,0.5,0.8", help="comma-separated g values")
    ap.add_argument("--samples", default="8,32", help="comma-separated Cycles sample counts (ascending)")
    ap.add_argument("--resolution", type=int, default=64)
    ap.add_argument("--light-directions", type=int, default=1024)
    ap.add_argument("--steps-per-voxel", type=float, default=2.0)
    ap.add_argument("--threads", type=int, default=0)
    ap.add_argument("--reuse", action="store_true", help="keep renders already in --work")
    ap.add_argument("--case", choices=["transport", "painted", "both"], default="both")
    ap.add_argument("--scene", choices=["cloud", "smoke", "both"], default="both",
                    help="transport case: the stylized demo cloud, real smoke (tests/data/usd_smoke_000002.vdb), or both")
    ap.add_argument("--painted-views", default="front", help="comma-separated views of the example job")
    ap.add_argument("--painted-samples", type=int, default=8)
    args = ap.parse_args()
    gs = [float(g) for g in args.anisotropy.split(",")]
    samples = [int(s) for s in args.samples.split(",")]
    args.volstyle = os.path.abspath(args.volstyle)
    work = os.path.abspath(args.work)
    os.makedirs(work, exist_ok=True)
    with open(os.path.join(REPO, "jobs", "examples", "stylize_cloud.json")) as f:
        job = json.load(f)

    if args.case in ("painted", "both"):
        painted_case(args, work)
    if args.case == "painted":
        return
    scenes = []
    if args.scene in ("cloud", "both"):
        scenes.append(cloud_scene(args, work, job))
    if args.scene in ("smoke", "both"):
        scenes.append(smoke_scene(args))
    for scene in scenes:
        transport_case(args, work, scene, gs, samples)


def cloud_scene(args, work, job):
    """The stylized demo cloud (albedo and emission grids), the example's sky and sun, its front view."""
    vdb = os.path.join(work, "stylized", "volume.vdb")
    if not (args.reuse and os.path.exists(vdb)):
        stylize = dict(job)
        stylize["solve"] = dict(job["solve"], max_iterations=5)
        stylize["render"] = dict(job["render"], scattering="single")
        stylize["outputs"] = {"directory": os.path.join(work, "stylized"), "renders": ["volume"]}
        sj = os.path.join(work, "stylize.json")
        with open(sj, "w") as f:
            json.dump(stylize, f, indent=1)
        run([args.volstyle, "demo", "--job", os.path.join(REPO, "jobs", "examples", "stylize_cloud.json"),
             "--base", work])
        run([args.volstyle, "run", sj, "--base", work, "--progress", "none"], cwd=work)
    cam = next(v for v in job["views"] if v["name"] == "front")["camera"]
    return {"name": "cloud", "vdb": vdb, "up": "y",
            "camera_to_world": camera_to_world(cam["position"], cam["look_at"], [0.0, 1.0, 0.0]),
            "fov_y_deg": cam["fov_y_deg"], "lighting": job["lighting"],
            "volume": {"albedo_grid": "albedo", "emission_grid": "emission"}, "medium": {}, "blender": []}


def smoke_scene(args):
    """Real smoke: OpenUSD's test plume (tests/data/usd_smoke_000002.vdb, density only, Z up), density x 4
    (optical depth up to about 20 through the core), a constant smoke albedo, a sky and a sun from above."""
    albedo = [0.9, 0.88, 0.85]
    scale = 4.0
    # World box x [-3.3, 3.3], y [-3.2, 3.2], z [-1.2, 9.2] (vdb_print -l): seen from -y.
    return {"name": "smoke", "vdb": os.path.join(REPO, "tests", "data", "usd_smoke_000002.vdb"), "up": "z",
            "camera_to_world": camera_to_world([0.0, -19.0, 4.5], [0.0, 0.0, 4.0], [0.0, 0.0, 1.0]),
            "fov_y_deg": 40.0,
            "lighting": {"constant_radiance": [0.35, 0.45, 0.65],
                         "directional": [{"direction": [0.4, -0.3, 1.0], "irradiance": [6.0, 5.6, 5.0]}]},
            "volume": {"density_scale": scale}, "medium": {"albedo": albedo},
            "blender": ["--emission", "none", "--density-scale", str(scale),
                        "--albedo-constant", ",".join(map(str, albedo))]}


def transport_case(args, work, scene, gs, samples):
    """For each g: volstyle "multiple" against Cycles with 64 volume bounces, beside Cycles' seed-to-seed noise."""
    name, vdb = scene["name"], scene["vdb"]
    camera_json = {"camera_to_world": scene["camera_to_world"], "fov_y_deg": scene["fov_y_deg"],
                   "width": args.resolution, "height": args.resolution}
    cam_file = os.path.join(work, f"{name}_front_camera.json")
    with open(cam_file, "w") as f:
        json.dump(camera_json, f, indent=1)
    lighting = dict(scene["lighting"], light_directions=args.light_directions)
    blender_light = sun_and_sky_args(lighting)
    prefix = name + "_"

    def volstyle_render(tag, scattering, g):
        exr = os.path.join(work, prefix + tag, "views", "front.exr")
        if args.reuse and os.path.exists(exr):
            return exr, 0.0
        rj = {"schema_version": "1.1", "job_id": prefix + tag, "task": "render",
              "volume": dict({"file": vdb, "up_axis": scene["up"]}, **scene["volume"]),
              "medium": dict(scene["medium"], anisotropy=g), "lighting": lighting,
              "views": [{"name": "front", "camera": {"camera_to_world": camera_json["camera_to_world"],
                                                     "fov_y_deg": scene["fov_y_deg"],
                                                     "resolution": [args.resolution, args.resolution]}}],
              "render": {"steps_per_voxel": args.steps_per_voxel, "basis": "trilinear", "scattering": scattering},
              "outputs": {"directory": os.path.join(work, prefix + tag), "renders": ["targets"]}}
        path = os.path.join(work, prefix + tag + ".json")
        with open(path, "w") as f:
            json.dump(rj, f, indent=1)
        _, t = run([args.volstyle, "run", path, "--progress", "none"], cwd=work)
        return exr, t

    def blender_render(g, n, seed):
        exr = os.path.join(work, f"{prefix}cycles_g{g}_{n}spp_seed{seed}.exr")
        if args.reuse and os.path.exists(exr):
            return exr, 0.0
        cmd = [args.blender, "--background", "--factory-startup", "--python",
               os.path.join(HERE, "blender_principled_volume.py"), "--", "--vdb", vdb, "--camera", cam_file,
               "--out", exr, "--up", scene["up"], "--samples", str(n), "--seed", str(seed), "--threads",
               str(args.threads), "--scattering", "multiple", "--anisotropy", str(g)] + blender_light + scene["blender"]
        _, t = run(cmd)
        return exr, t

    for g in gs:
        ref_exr, t_vs = volstyle_render(f"volstyle_multiple_g{g}", "multiple", g)
        ref, alpha, w, h = read_rgba(ref_exr)
        mask = [a > 0.01 for a in alpha]
        print(f"{name} g {g}: volstyle multiple {w}x{h} in {t_vs:.1f} s, {sum(mask)} pixels with alpha > 0.01")
        renders = {}
        for n in samples:
            for seed in ([0, 1] if n == samples[0] else [0]):
                exr, t = blender_render(g, n, seed)
                renders[(n, seed)] = read_rgba(exr)[0]
                print(f"{name} g {g}: cycles {n} spp seed {seed} in {t:.1f} s")
        seed_to_seed, _ = stats(renders[(samples[0], 1)], renders[(samples[0], 0)], mask)
        rows = []
        for n in samples:
            rel, ratio = stats(ref, renders[(n, 0)], mask)
            noise = seed_to_seed * math.sqrt(samples[0] / n)  # seed-to-seed RMS at n samples (1/N variance)
            verdict = "within" if rel <= 1.5 * noise + 0.01 else "OUTSIDE"
            rows.append((n, rel))
            print(f"RESULT {name} g={g} samples={n} volstyle_vs_cycles_rel_rms={rel:.4f} cycles_seed_to_seed={noise:.4f}"
                  f"{'' if n == samples[0] else ' (scaled from ' + str(samples[0]) + ' spp)'} "
                  f"mean_ratio_cycles_over_volstyle=({ratio[0]:.4f}, {ratio[1]:.4f}, {ratio[2]:.4f}) "
                  f"{verdict} 1.5 x seed-to-seed + 1% = {1.5 * noise + 0.01:.4f}")
        print(f"RESULT {name} g={g} blocks_cycles_over_volstyle_at_{samples[-1]}spp="
              + block_ratios(renders[(samples[-1], 0)], ref, mask, w, h))
        if len(rows) >= 2:
            (n1, e1), (n2, e2) = rows[0], rows[-1]
            bias = systematic_part(n1, e1, n2, e2)
            print(f"RESULT {name} g={g} systematic_part={bias or 0.0:.4f}"
                  f"{' (negative estimate: none measurable)' if bias is None else ''}")
        if g == 0.0:
            single_exr, _ = volstyle_render("volstyle_single_g0", "single", 0.0)
            single = read_rgba(single_exr)[0]
            rel, ratio = stats(single, renders[(samples[-1], 0)], mask)
            print(f"RESULT {name} g=0 volstyle_single_vs_cycles_bounces_rel_rms={rel:.4f} "
                  f"mean_ratio_cycles_over_volstyle_single=({ratio[0]:.4f}, {ratio[1]:.4f}, {ratio[2]:.4f})")


def block_ratios(cycles, volstyle, mask, w, h, blocks=4):
    """Cycles / volstyle (sum of RGB) over the masked pixels of each of blocks x
    blocks image blocks, rows top first: where in the image a systematic part
    lies ('-': no pixel of the volume)."""
    rows = []
    for by in range(blocks):
        row = []
        for bx in range(blocks):
            sc = sv = 0.0
            for y in range(by * h // blocks, (by + 1) * h // blocks):
                for x in range(bx * w // blocks, (bx + 1) * w // blocks):
                    p = y * w + x
                    if mask[p]:
                        sc += sum(cycles[p * 3:p * 3 + 3])
                        sv += sum(volstyle[p * 3:p * 3 + 3])
            row.append(f"{sc / sv:.2f}" if sv > 0 else "-")
        rows.append(" ".join(row))
    return " / ".join(rows)


def weighted_residual(render, target, weight):
    """volstyle's per-view residual: sqrt(sum w |r - t|^2 / sum w |t|^2), RGB, w = the painting's alpha."""
    num = den = 0.0
    for p, w in enumerate(weight):
        for c in range(3):
            t = target[p * 3 + c]
            num += w * (render[p * 3 + c] - t) ** 2
            den += w * t * t
    return math.sqrt(num / den)


def painted_case(args, work):
    """The example stylize job as a TD runs it (render.scattering auto), its
    result rendered in Cycles from the painted view: the residual against the
    painting there, beside the one volstyle reports for its own render."""
    job_path = os.path.join(REPO, "jobs", "examples", "stylize_cloud.json")
    out = os.path.join(work, "painted")
    report_path = os.path.join(out, "report.json")
    if not (args.reuse and os.path.exists(report_path)):
        run([args.volstyle, "demo", "--job", job_path, "--base", work])
        run([args.volstyle, "run", job_path, "--base", work, "--out", out, "--progress", "none"], cwd=work)
    with open(report_path) as f:
        report = json.load(f)
    chosen = report["scattering"]["chosen"]
    reported = {v["view"]: v["weighted_relative_rms"] for v in report["views"]}
    with open(job_path) as f:
        job = json.load(f)
    blender_light = sun_and_sky_args(job["lighting"])
    for view in args.painted_views.split(","):
        target_file = next(v["target"]["file"] for v in job["views"] if v["name"] == view)
        target, weight, w, h = read_rgba(os.path.join(work, target_file))
        own, _, _, _ = read_rgba(os.path.join(out, "views", f"{view}_result.exr"))
        own_residual = weighted_residual(own, target, weight)
        renders = []
        for seed in (0, 1):
            exr = os.path.join(work, f"painted_{view}_cycles_{chosen}_{args.painted_samples}spp_seed{seed}.exr")
            if not (args.reuse and os.path.exists(exr)):
                _, t = run([args.blender, "--background", "--factory-startup", "--python",
                            os.path.join(HERE, "blender_principled_volume.py"), "--", "--vdb",
                            os.path.join(out, "volume.vdb"), "--camera", os.path.join(out, "cameras.json"),
                            "--camera-name", view, "--out", exr, "--up", "y", "--samples",
                            str(args.painted_samples), "--seed", str(seed), "--threads", str(args.threads),
                            "--scattering", chosen] + blender_light)
                print(f"painted {view}: cycles {args.painted_samples} spp seed {seed} in {t:.1f} s")
            renders.append(read_rgba(exr)[0])
        cycles = [weighted_residual(r, target, weight) for r in renders]
        # Cycles' noise adds to its residual: E|r - t|² = |mean - t|² + σ². The
        # two seeds measure it (E|r0 - r1|² = 2σ², relative to the painting
        # like the residual), so the residual of their mean, less σ²/2, is the
        # residual of the noise-free Cycles render.
        mean = [(a + b) / 2 for a, b in zip(renders[0], renders[1])]
        seed_to_seed = math.sqrt(sum(w * sum((renders[0][p * 3 + c] - renders[1][p * 3 + c]) ** 2 for c in range(3))
                                     for p, w in enumerate(weight)) /
                                 sum(w * sum(target[p * 3 + c] ** 2 for c in range(3)) for p, w in enumerate(weight)))
        of_mean = weighted_residual(mean, target, weight)
        noise_free = math.sqrt(max(of_mean ** 2 - seed_to_seed ** 2 / 4, 0.0))
        ratio = noise_free / own_residual
        print(f"RESULT painted view={view} scattering={chosen} volstyle_reported={reported[view]:.4f} "
              f"volstyle_recomputed={own_residual:.4f} cycles_residual_per_seed=({cycles[0]:.4f}, {cycles[1]:.4f}) "
              f"of_their_mean={of_mean:.4f} seed_to_seed={seed_to_seed:.4f} noise_free={noise_free:.4f} "
              f"ratio_cycles_over_volstyle={ratio:.3f} {'within' if ratio <= 1.2 else 'OUTSIDE'} 1.2")


if __name__ == "__main__":
    main()
