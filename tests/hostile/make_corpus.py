#!/usr/bin/env python3
"""Writes tests/hostile/corpus/*.json (the committed hostile jobs) and
tests/hostile/expectations.json (file -> place, exit code, substrings the
ticket's result.json message must contain).

Paths in the jobs are relative to the worker's --base (the test's temp root):
data/ is the input root, out/ the output root, outside/ is neither, spool/ is
the spool. Files under data/ marked "runtime" are written by the test
(tests/hostile/hostile_fixture.cpp): symlinks, a FIFO, truncated copies of real
files, VDBs of the wrong kind. Rerun after editing: python3 make_corpus.py
"""
import json, os, copy

HERE = os.path.dirname(os.path.abspath(__file__))
CORPUS = os.path.join(HERE, "corpus")

CAM = {"position": [0, 0, 3], "look_at": [0, 0, 0], "fov_y_deg": 40, "resolution": [32, 32]}
RENDER = {
    "schema_version": "1.0", "task": "render",
    "volume": {"file": "data/cloud.vdb"},
    "lighting": {"light_directions": 16},
    "views": [{"name": "front", "camera": CAM}],
    "outputs": {"renders": ["targets"]},
}
STYLIZE = {
    "schema_version": "1.0", "task": "stylize",
    "volume": {"file": "data/cloud.vdb"},
    "lighting": {"light_directions": 16},
    "views": [{"name": "front", "camera": CAM, "target": {"file": "data/target.exr"}, "weight": "none"}],
    "solve": {"unknowns": "emission", "max_iterations": 2},
    "outputs": {"renders": ["targets"]},
}

jobs = {}      # name -> text (str) or dict
expect = {}    # name -> {place, exit, contains[]}


def job(name, base=RENDER, patch=None, place="failed", exit=2, contains=(), text=None, job_id=None):
    if text is not None:
        jobs[name] = text
    else:
        d = copy.deepcopy(base)
        d["job_id"] = job_id if job_id is not None else name
        if patch:
            patch(d)
        jobs[name] = d
    expect[name] = {"place": place, "exit": exit, "contains": list(contains)}
    if job_id is not None:
        expect[name]["job"] = job_id


def set_(path, value):
    def f(d):
        cur = d
        for k in path[:-1]:
            cur = cur[k]
        cur[path[-1]] = value
    return f


def chain(*fs):
    def f(d):
        for g in fs:
            g(d)
    return f

# --- malformed JSON (layer 1) -------------------------------------------------
job("syntax_truncated", text='{"schema_version": "1.0", "job_id": "syntax_truncated", "task": ', contains=["spec.json", "invalid JSON"])
job("syntax_trailing_garbage", text='{"schema_version": "1.0", "job_id": "syntax_trailing_garbage"} }}', contains=["spec.json", "invalid JSON"])
job("syntax_nan_literal", text=json.dumps(RENDER)[:-1] + ', "job_id": "syntax_nan_literal", "frame": NaN}', contains=["spec.json", "invalid JSON"])
job("syntax_infinity_literal", text=json.dumps(RENDER)[:-1] + ', "job_id": "syntax_infinity_literal", "frame": Infinity}', contains=["spec.json", "invalid JSON"])
job("syntax_empty_file", text="", contains=["spec.json", "invalid JSON"])
job("syntax_top_level_array", text="[1, 2, 3]", contains=["spec.json"])
job("syntax_lone_surrogate", text=json.dumps(RENDER)[:-1] + ', "job_id": "syntax_lone_surrogate", "device": "\\ud800"}', contains=["spec.json", "invalid JSON"])
job("duplicate_key", text='{"schema_version": "1.0", "job_id": "duplicate_key", "task": "render", "task": "stylize", "volume": {"file": "data/cloud.vdb"}}', contains=["duplicate", "task"])

# --- wrong types, huge numbers (layer 3) ---------------------------------------
job("type_volume_string", patch=set_(["volume"], "data/cloud.vdb"), contains=["/volume", "object"])
job("type_views_object", patch=set_(["views"], {"front": CAM}), contains=["/views", "array"])
job("type_resolution_strings", patch=set_(["views", 0, "camera", "resolution"], ["32", "32"]), contains=["/views/0/camera/resolution"])
job("type_job_id_null", patch=set_(["job_id"], None), contains=["/job_id"])
job("type_null_volume_file", patch=set_(["volume", "file"], None), contains=["/volume/file"])
# Numbers beyond double / int64: the text is patched, JSON cannot write them.
RENDER_TEXT = json.dumps(RENDER)
job("number_huge_exponent", text=RENDER_TEXT.replace('"fov_y_deg": 40', '"fov_y_deg": 1e400')[:-1] + ', "job_id": "number_huge_exponent"}',
    contains=["spec.json", "invalid JSON", "1e400"])
job("number_huge_integer", text=RENDER_TEXT.replace('"light_directions": 16', '"light_directions": 123456789012345678901234567890')[:-1]
    + ', "job_id": "number_huge_integer"}', contains=["/lighting/light_directions"])
job("number_negative_scale", patch=set_(["volume", "density_scale"], -1), contains=["/volume/density_scale"])
job("number_light_directions_absurd", patch=set_(["lighting", "light_directions"], 1000000000), contains=["/lighting/light_directions"])
job("job_id_traversal", job_id="../../evil", contains=["/job_id"])

# --- absurd sizes ----------------------------------------------------------------
job("resolution_over_schema", patch=set_(["views", 0, "camera", "resolution"], [100000, 100000]), contains=["/views/0/camera/resolution"])
job("resolution_absurd_memory", patch=chain(set_(["views", 0, "camera", "resolution"], [65536, 65536]),
                                           lambda d: d["views"].extend([{"name": f"v{i}", "camera": {**CAM, "resolution": [65536, 65536]}} for i in range(3)])),
    contains=["estimated host memory", "--max-host-memory", "view renders"])
job("novel_views_absurd_memory", patch=chain(set_(["views", 0, "camera", "resolution"], [16384, 16384]),
                                            set_(["outputs", "renders"], ["targets", "novel"]),
                                            set_(["outputs", "novel_views"], {"count": 1024})),
    contains=["estimated host memory", "novel views"])
job("voxels_absurd_tile", patch=set_(["volume", "file"], "data/huge_tile.vdb"), contains=["estimated host memory", "--max-host-memory", "volume fields", "huge_tile.vdb"])

# --- cameras ---------------------------------------------------------------------
job("camera_zero_width", patch=set_(["views", 0, "camera", "resolution"], [0, 32]), contains=["/views/0/camera/resolution"])
job("camera_zero_fov", patch=set_(["views", 0, "camera", "fov_y_deg"], 0), contains=["/views/0/camera/fov_y_deg"])
job("camera_zero_focal_length", patch=lambda d: d["views"][0].__setitem__("camera", {"position": [0, 0, 3], "look_at": [0, 0, 0], "focal_length": 0, "horizontal_aperture": 36, "resolution": [32, 32]}),
    contains=["/views/0/camera/focal_length"])
job("camera_position_is_look_at", patch=set_(["views", 0, "camera", "position"], [0, 0, 0]), contains=["/views/0/camera"])
job("camera_faces_away", patch=set_(["views", 0, "camera", "look_at"], [0, 0, 6]), contains=["/views/0/camera"])
job("camera_inside_volume", patch=set_(["views", 0, "camera", "position"], [0, 0, 0.3]), place="done", exit=0, contains=[])
job("camera_singular_matrix", patch=lambda d: d["views"][0].__setitem__("camera", {"camera_to_world": [0] * 15 + [1], "fov_y_deg": 40, "resolution": [32, 32]}),
    contains=["/views/0/camera"])

# --- input files: missing, broken, wrong kind ------------------------------------
job("file_missing_volume", patch=set_(["volume", "file"], "data/no_such.vdb"), exit=3, contains=["/volume/file", "no_such.vdb"])
job("file_volume_is_directory", patch=set_(["volume", "file"], "data"), contains=["/volume/file", "data"])
job("file_volume_fifo", patch=set_(["volume", "file"], "data/fifo.vdb"), contains=["/volume/file", "fifo.vdb", "not a regular file"])
job("vdb_truncated_real", patch=set_(["volume", "file"], "data/truncated_real.vdb"), exit=3, contains=["truncated_real.vdb"])
job("vdb_truncated_header", patch=set_(["volume", "file"], "data/truncated_header.vdb"), exit=3, contains=["truncated_header.vdb"])
job("vdb_corrupt_middle", patch=set_(["volume", "file"], "data/corrupt.vdb"), exit=3, contains=["corrupt.vdb"])
job("vdb_text_file", patch=set_(["volume", "file"], "data/text.vdb"), exit=3, contains=["text.vdb"])
job("vdb_empty_file", patch=set_(["volume", "file"], "data/empty.vdb"), exit=3, contains=["empty.vdb"])
job("vdb_vec3_density", patch=set_(["volume", "file"], "data/vec3_density.vdb"), exit=3, contains=["vec3_density.vdb", "density"])
job("vdb_level_set", patch=set_(["volume", "file"], "data/level_set.vdb"), exit=3, contains=["level_set.vdb", "level set"])
job("vdb_empty_grid", patch=set_(["volume", "file"], "data/empty_grid.vdb"), exit=3, contains=["empty_grid.vdb", "no active voxels"])
job("vdb_missing_grid", patch=set_(["volume", "density_grid"], "smoke"), exit=3, contains=["cloud.vdb", "smoke"])
job("vdb_ambiguous_grid", patch=set_(["volume", "file"], "data/two_densities.vdb"), exit=3, contains=["two_densities.vdb", "ambiguous"])
job("vdb_nan_density", patch=set_(["volume", "file"], "data/nan_density.vdb"), place="done", exit=0, contains=[])
job("exr_truncated_target", base=STYLIZE, patch=set_(["views", 0, "target", "file"], "data/truncated.exr"), exit=3, contains=["truncated.exr"])
job("exr_garbage_target", base=STYLIZE, patch=set_(["views", 0, "target", "file"], "data/garbage.exr"), exit=3, contains=["garbage.exr"])
job("exr_wrong_size_target", base=STYLIZE, patch=set_(["views", 0, "target", "file"], "data/target_64.exr"), contains=["/views/0/target/file", "64x64"])
job("exr_nan_inf_target", base=STYLIZE, patch=set_(["views", 0, "target", "file"], "data/nan_target.exr"), place="done", exit=0, contains=[])
job("hdr_truncated_env", patch=set_(["lighting", "environment"], {"file": "data/truncated.hdr"}), exit=3, contains=["truncated.hdr"])
job("hdr_garbage_env", patch=set_(["lighting", "environment"], {"file": "data/garbage.hdr"}), contains=["garbage.hdr", "environment map", "--max-host-memory"])  # its header claims 999999999^2 pixels
job("exr_nan_env", patch=set_(["lighting", "environment"], {"file": "data/nan_env.exr"}), place="done", exit=0, contains=[])

# --- confinement -------------------------------------------------------------------
job("path_dotdot_volume", patch=set_(["volume", "file"], "data/../outside/secret.vdb"), contains=["/volume/file", "outside the allowed input roots"])
job("path_absolute_outside", base=STYLIZE, patch=set_(["views", 0, "target"], {"file": "/etc/passwd", "colorspace": "scene_linear"}), contains=["/views/0/target/file", "outside the allowed input roots", "/etc/passwd"])
job("path_symlink_file_out", patch=set_(["volume", "file"], "data/link_secret.vdb"), contains=["/volume/file", "resolves to", "outside/secret.vdb"])
job("path_symlink_dir_out", patch=set_(["volume", "file"], "data/dirlink/secret.vdb"), contains=["/volume/file", "resolves to", "outside/secret.vdb"])
job("path_env_outside", patch=set_(["lighting", "environment"], {"file": "outside/env.hdr"}), contains=["/lighting/environment/file", "outside the allowed input roots"])
job("path_weight_symlink_out", base=STYLIZE, patch=set_(["views", 0, "weight"], {"file": "data/link_weight.exr"}), contains=["/views/0/weight/file", "resolves to"])
job("path_from_exr_outside", patch=lambda d: d["views"][0].__setitem__("camera", {"from_exr": "outside/secret.exr"}), contains=["/views/0/camera/from_exr", "outside the allowed input roots"])
job("path_output_absolute_outside", patch=set_(["outputs", "directory"], "/tmp/volstyle_hostile_evil_output"), contains=["/outputs/directory", "outside the allowed output roots"])
job("path_output_symlink_escape", patch=set_(["outputs", "directory"], "out/escape/x"), contains=["/outputs/directory", "resolves to"])
job("path_output_into_spool", patch=set_(["outputs", "directory"], "spool/new/evil"), contains=["/outputs/directory", "spool"])
job("path_output_is_root", patch=set_(["outputs", "directory"], "out"), contains=["/outputs/directory", "out"])  # caught first as "not a volstyle output directory"; an empty root: "not the root itself" (test_confinement)
job("path_output_dotdot", patch=set_(["outputs", "directory"], "out/../outside/x"), contains=["/outputs/directory", "outside the allowed output roots"])

# --- duplicate job ids: two tickets, one output directory ----------------------------
job("dup_first", job_id="dup_job", place="done", exit=0)
job("dup_second", job_id="dup_job", place="done", exit=0)
job("dup_inflight", patch=set_(["outputs", "directory"], "out/busy"), contains=["/outputs/directory", "same output directory", "busy"])

# --- long strings, reserved ids, overflowing numbers (each killed or misled a worker) ---
# std::regex recursed once per character: 50 000 characters were a SIGSEGV in
# validate, run, submit and every serve worker that claimed the ticket.
LONG = "a" * 50000
job("long_job_id", job_id=LONG, contains=["/job_id", "at most 128"])
job("long_view_name", patch=set_(["views", 0, "name"], LONG), contains=["/views/0/name"])
job("long_schema_version", patch=set_(["schema_version"], "1." + "0" * 50000), contains=["/schema_version"])
job("long_density_grid", patch=set_(["volume", "density_grid"], LONG), contains=["/volume/density_grid"])
job("long_unknown_key", patch=lambda d: d.__setitem__("k" * 50000, 1), contains=["unknown field"])
job("long_string_beyond_cap", patch=set_(["volume", "file"], "d" * 70000), contains=["spec.json", "a string longer than 65536 bytes"])
job("job_id_dot", job_id=".", patch=lambda d: d.pop("outputs") and d.__setitem__("outputs", {"renders": ["targets"]}),
    contains=["/job_id", "reserved"])
job("job_id_dotdot", job_id="..", patch=lambda d: d.pop("outputs") and d.__setitem__("outputs", {"renders": ["targets"]}),
    contains=["/job_id", "reserved"])
job("number_overflow_irradiance", patch=set_(["lighting", "directional"], [{"direction": [0, 0, 1], "irradiance": [1e308, 1, 1]}]),
    contains=["/lighting/directional/0/irradiance/0", "beyond volstyle's range"])
job("number_overflow_density_scale", patch=set_(["volume", "density_scale"], 1e308), contains=["/volume/density_scale", "beyond volstyle's range"])
job("number_overflow_constant_radiance", patch=set_(["lighting", "constant_radiance"], [1e308, 1e308, 1e308]),
    contains=["/lighting/constant_radiance/0", "beyond volstyle's range"])
job("duplicate_key_nested", text='{"schema_version": "1.0", "job_id": "duplicate_key_nested", "task": "render", "volume": {"file": "data/cloud.vdb", "file": "data/other.vdb"}, '
    '"lighting": {"light_directions": 16}, "views": [{"name": "front", "camera": {"position": [0, 0, 3], "look_at": [0, 0, 0], "fov_y_deg": 40, "resolution": [32, 32]}}], '
    '"outputs": {"renders": ["targets"]}}', contains=["duplicate field", "/volume/file"])

# --- nested outputs: publishing replaces a directory whole ---------------------------
# The test publishes out/published/ and out/around/ + out/around/inner/ by hand
# before serving (tickets are claimed in no fixed order among themselves).
job("nest_inside_published", patch=set_(["outputs", "directory"], "out/published/keepme"),
    contains=["/outputs/directory", "lies inside the published output directory", "out/published"])
job("nest_around_published", patch=set_(["outputs", "directory"], "out/around"),
    contains=["/outputs/directory", "holds the published output directory", "out/around/inner"])
job("nest_beside_published", place="done", exit=0, patch=set_(["outputs", "directory"], "out/published_too"))
job("dup_inflight_nested", patch=set_(["outputs", "directory"], "out/busy/inner"), contains=["/outputs/directory", "lies inside", "busy"])

# The sentinel: valid, queued last; the worker must still be serving.
job("zz_valid_after_all", place="done", exit=0)

jobs = {k: v for k, v in jobs.items()}
for f in os.listdir(CORPUS):
    if f.endswith(".json"):
        os.remove(os.path.join(CORPUS, f))
for name, content in sorted(jobs.items()):
    with open(os.path.join(CORPUS, name + ".json"), "w") as fh:
        fh.write(content if isinstance(content, str) else json.dumps(content, indent=2) + "\n")
with open(os.path.join(HERE, "expectations.json"), "w") as fh:
    json.dump(expect, fh, indent=1, sort_keys=True)
    fh.write("\n")
print(len(jobs), "jobs")
