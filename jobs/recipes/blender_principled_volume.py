"""Render a volstyle result VDB in Blender (Cycles) the way volstyle renders it.

    blender --background --factory-startup --python jobs/recipes/blender_principled_volume.py -- \
        --vdb OUT/volume.vdb --camera CAM.json --out render.exr \
        [--env map.hdr [--env-intensity 1] [--env-rotation 0] | --constant r,g,b] \
        [--sun dx,dy,dz,r,g,b ...] [--up y|z] [--anisotropy 0] [--scattering single|multiple]
        [--samples 256] [--seed 0]

Single scattering (or, with --scattering multiple, as the job's
render.scattering "multiple": 64 volume bounces and the emission scattered too),
the job's phase (--anisotropy = medium.anisotropy, the Henyey-Greenstein g; 0
isotropic), the same camera rays (one per pixel centre)
and the same lights as volstyle, so the result matches volstyle's own render of
the view to within Monte Carlo noise (jobs/recipes/README.md gives the numbers).

Wiring (DESIGN.md "Facts measured about Blender 3.4"):
  * Principled Volume: Density 1 x attribute `density` (= sigma_t, per world
    unit), Color white x attribute `albedo`, Absorption Color black (so that
    extinction = density and scattering = albedo x density), Anisotropy =
    --anisotropy (Blender's Henyey-Greenstein g, forward for g > 0, as volstyle's),
    Emission Strength = attribute `density` x Emission Color = attribute
    `emission` (Le): Cycles' emission is per unit length, not multiplied by
    density, so it must be sigma_t * Le, and taking the product of the two
    interpolated grids is exactly volstyle's model. (`--emission sigma` wires
    the single grid `emission_sigma` = sigma_t * Le at Strength 1 instead:
    simpler, but interpolating the product differs between voxels.)
    Emission gated by Light Path > Is Camera Ray: volstyle scatters only
    external light, Cycles would also scatter the volume's own emission once.
    Blackbody 0.
  * Volume data: render precision FULL, clipping 0, object space; the object is
    shifted by -0.5 voxel (Cycles samples voxel i at index i + 0.5, OpenVDB and
    volstyle at i).
  * Cycles on the CPU: volume bounces 0 and diffuse/glossy/transmission 0
    (single scattering), transparent bounces 1024 (the volume's boundary mesh
    must not block shadow rays), no clamping, no denoising, no adaptive sampling, box pixel
    filter of the minimum width (0.01 px: every sample goes through the pixel
    centre, like volstyle's one ray per pixel), small volume step.
  * World: constant colour or a lat-long map. Blender's map frame is volstyle's
    (Z up, image centre +X); for a Y-up volume (`--up y`, Houdini/USD) and a
    rotation the direction is turned with volstyle's mapFromWorld
    (engine/scene/lighting.hpp) through a Mapping node.
  * Colour management: view transform Standard, look None, exposure 0, gamma 1;
    the output is a linear float EXR (RGBA; A = 1 where the world is visible).

Camera JSON (in the VDB's world space), either one camera
    {"camera_to_world": [16 numbers, row-major 4x4, column vectors, camera looks down -Z, +Y up],
     "fov_y_deg": 40, "width": 128, "height": 128}
or the cameras.json a volstyle job writes ({"cameras": [{"name", "camera_to_world", "fov_y_deg",
"resolution": [w, h]}, ...]}) with --camera-name.
"""

import argparse
import json
import math
import sys

import bpy
from mathutils import Matrix, Vector


def parse_args():
    argv = sys.argv[sys.argv.index("--") + 1:] if "--" in sys.argv else []
    p = argparse.ArgumentParser(prog="blender_principled_volume.py", description=__doc__.split("\n")[0])
    p.add_argument("--vdb", required=True, help="volstyle result VDB (density, albedo, emission_sigma)")
    p.add_argument("--camera", required=True,
                   help="camera JSON: camera_to_world (row-major), fov_y_deg, width, height; or volstyle's cameras.json")
    p.add_argument("--camera-name", help="which camera of a cameras.json (default: the first)")
    p.add_argument("--out", required=True, help="output EXR (linear float RGBA)")
    p.add_argument("--env", help="lat-long environment map (.exr/.hdr)")
    p.add_argument("--env-intensity", type=float, default=1.0)
    p.add_argument("--env-rotation", type=float, default=0.0, help="degrees about the up axis (volstyle's rotation_deg)")
    p.add_argument("--constant", default=None, help="constant environment radiance r,g,b (default 1,1,1 without --env)")
    p.add_argument("--sun", action="append", default=[],
                   help="directional light dx,dy,dz,r,g,b: direction toward the light, irradiance (repeatable)")
    p.add_argument("--up", choices=["y", "z"], default="y", help="up axis of the VDB's world space (volstyle up_axis)")
    p.add_argument("--anisotropy", type=float, default=0.0,
                   help="Henyey-Greenstein g in (-1, 1): the job's medium.anisotropy (Principled Volume Anisotropy)")
    p.add_argument("--scattering", choices=["single", "multiple"], default="single",
                   help="the job's render.scattering: multiple = 64 volume bounces, emission scattered as well")
    p.add_argument("--samples", type=int, default=256)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--threads", type=int, default=0, help="0 = all cores")
    p.add_argument("--density-scale", type=float, default=1.0, help="Principled Volume Density (1 for volstyle output)")
    p.add_argument("--emission", choices=["sigma", "density_times_le", "none"], default="density_times_le",
                   help="density_times_le (default): Emission Color = attribute emission (Le), Strength = attribute "
                        "density (Cycles multiplies the interpolated fields, exactly like volstyle); sigma: Emission "
                        "Color = attribute emission_sigma, Strength 1 (one grid, but trilinear(sigma*Le) differs from "
                        "trilinear(sigma)*trilinear(Le) between voxels); none: no emission")
    p.add_argument("--scatter", choices=["albedo", "none"], default="albedo",
                   help="none: Color black (absorption only), to check emission on its own")
    p.add_argument("--albedo-constant", default=None,
                   help="r,g,b: Color = this constant instead of the attribute albedo (a VDB with density only, "
                        "as volstyle's medium.albedo)")
    p.add_argument("--step-rate", type=float, default=0.25, help="Cycles volume step rate (x voxel size)")
    p.add_argument("--no-half-voxel-shift", action="store_true", help="for checking the shift only")
    args = p.parse_args(argv)
    if not -1.0 < args.anisotropy < 1.0:
        p.error(f"--anisotropy {args.anisotropy}: must lie strictly between -1 and 1")
    return args


def floats(text, n, what):
    v = [float(x) for x in text.split(",")]
    if len(v) != n:
        raise SystemExit(f"{what}: expected {n} comma-separated numbers, got '{text}'")
    return v


def read_camera(path, name=None):
    """One camera: {camera_to_world, fov_y_deg, width, height} or {..., resolution: [w, h]},
    or volstyle's cameras.json ({"cameras": [{name, camera_to_world, fov_y_deg, resolution}]}),
    picking `name` (default: the first)."""
    with open(path) as f:
        cam = json.load(f)
    if "cameras" in cam:
        cams = cam["cameras"]
        if not cams:
            raise SystemExit(f"{path}: no cameras")
        if name is None:
            cam = cams[0]
        else:
            found = [c for c in cams if c.get("name") == name]
            if not found:
                raise SystemExit(f"{path}: no camera named '{name}' (cameras: {', '.join(c.get('name', '?') for c in cams)})")
            cam = found[0]
    if "resolution" in cam and "width" not in cam:
        cam["width"], cam["height"] = cam["resolution"]
    for key in ("camera_to_world", "fov_y_deg", "width", "height"):
        if key not in cam:
            raise SystemExit(f"{path}: missing field '{key}'")
    m = cam["camera_to_world"]
    if len(m) != 16:
        raise SystemExit(f"{path}: camera_to_world must have 16 numbers (row-major 4x4), got {len(m)}")
    return Matrix([m[0:4], m[4:8], m[8:12], m[12:16]]), float(cam["fov_y_deg"]), int(cam["width"]), int(cam["height"])


def map_from_world(up, rotation_deg):
    """volstyle's EnvironmentMap::mapFromWorld: rotateZ(-rotation) * upBasis(up)."""
    basis = Matrix.Identity(3) if up == "z" else Matrix(((1, 0, 0), (0, 0, -1), (0, 1, 0)))  # map = (x, -z, y)
    return Matrix.Rotation(math.radians(-rotation_deg), 3, "Z") @ basis


def clear_scene():
    for o in list(bpy.data.objects):
        bpy.data.objects.remove(o, do_unlink=True)
    for coll in (bpy.data.meshes, bpy.data.lights, bpy.data.cameras, bpy.data.materials, bpy.data.volumes):
        for block in list(coll):
            coll.remove(block)


def add_volume(args, scene):
    vol = bpy.data.volumes.new("volstyle")
    vol.filepath = bpy.path.abspath(args.vdb)
    if not vol.grids.load():
        raise SystemExit(f"{args.vdb}: Blender cannot load the VDB ({vol.grids.error_message})")
    names = [g.name for g in vol.grids]
    needed = ["density"] + ([] if args.albedo_constant else ["albedo"]) + {"sigma": ["emission_sigma"], "density_times_le": ["emission"], "none": []}[args.emission]
    missing = [n for n in needed if n not in names]
    if missing:
        raise SystemExit(f"{args.vdb}: missing grid(s) {', '.join(missing)} (grids: {', '.join(names)})")
    vol.render.precision = "FULL"  # HALF (default) quantises sigma_t
    vol.render.clipping = 0.0      # the default 0.001 drops thin voxels
    vol.render.space = "OBJECT"
    vol.render.step_size = 0.0     # automatic: voxel size x scene step rate
    obj = bpy.data.objects.new("volstyle", vol)
    scene.collection.objects.link(obj)

    # Half-voxel shift: value i sits at index i in OpenVDB/volstyle, Cycles samples
    # it at i + 0.5; move the object by -0.5 voxel in the grid's own frame:
    # objectFromWorld = W * T(-0.5) * W^-1 with W the grid's index-to-object matrix.
    grid = vol.grids["density"]
    w = grid.matrix_object
    shift = Matrix.Identity(4) if args.no_half_voxel_shift else w @ Matrix.Translation((-0.5, -0.5, -0.5)) @ w.inverted()
    obj.matrix_world = shift
    for other in vol.grids:
        if other.name in needed:
            diff = max(abs(a - b) for ra, rb in zip(other.matrix_object, w) for a, b in zip(ra, rb))
            if diff > 1e-6:
                raise SystemExit(f"{args.vdb}: grid '{other.name}' has another transform than 'density' "
                                 "(the half-voxel shift assumes one)")

    mat = bpy.data.materials.new("volstyle_principled_volume")
    mat.use_nodes = True
    nodes, links = mat.node_tree.nodes, mat.node_tree.links
    nodes.clear()
    out = nodes.new("ShaderNodeOutputMaterial")
    pv = nodes.new("ShaderNodeVolumePrincipled")
    if args.scatter == "albedo" and args.albedo_constant:
        pv.inputs["Color"].default_value = (*floats(args.albedo_constant, 3, "--albedo-constant"), 1)
        pv.inputs["Color Attribute"].default_value = ""
    else:
        pv.inputs["Color"].default_value = (1, 1, 1, 1) if args.scatter == "albedo" else (0, 0, 0, 1)
        pv.inputs["Color Attribute"].default_value = "albedo" if args.scatter == "albedo" else ""
    pv.inputs["Density"].default_value = args.density_scale
    pv.inputs["Density Attribute"].default_value = "density"
    pv.inputs["Anisotropy"].default_value = args.anisotropy
    pv.inputs["Absorption Color"].default_value = (0, 0, 0, 1)
    pv.inputs["Blackbody Intensity"].default_value = 0.0
    pv.inputs["Temperature Attribute"].default_value = ""
    pv.inputs["Emission Color"].default_value = (0, 0, 0, 1)
    pv.inputs["Emission Strength"].default_value = 0.0
    # volstyle's light model: only light from outside the volume is scattered;
    # the volume's own emission reaches the camera along camera rays only. Cycles
    # with volume bounces 0 still adds emission seen through one scattering event
    # (measured: +53 % emission on the example with no lights at all), so the
    # emission is gated by Light Path > Is Camera Ray.
    # With --scattering multiple volstyle scatters the emission too: no gate.
    camera_only = nodes.new("ShaderNodeLightPath")
    gated = args.scattering == "single"
    if args.emission == "sigma":
        attr = nodes.new("ShaderNodeAttribute")
        attr.attribute_type = "GEOMETRY"
        attr.attribute_name = "emission_sigma"
        links.new(attr.outputs["Color"], pv.inputs["Emission Color"])
        if gated:
            links.new(camera_only.outputs["Is Camera Ray"], pv.inputs["Emission Strength"])
        else:
            pv.inputs["Emission Strength"].default_value = 1.0
    elif args.emission == "density_times_le":
        le = nodes.new("ShaderNodeAttribute")
        le.attribute_type = "GEOMETRY"
        le.attribute_name = "emission"
        links.new(le.outputs["Color"], pv.inputs["Emission Color"])
        sigma = nodes.new("ShaderNodeAttribute")
        sigma.attribute_type = "GEOMETRY"
        sigma.attribute_name = "density"
        gate = nodes.new("ShaderNodeMath")
        gate.operation = "MULTIPLY"
        links.new(sigma.outputs["Fac"], gate.inputs[0])
        if gated:
            links.new(camera_only.outputs["Is Camera Ray"], gate.inputs[1])
        else:
            gate.inputs[1].default_value = 1.0
        links.new(gate.outputs["Value"], pv.inputs["Emission Strength"])
    links.new(pv.outputs["Volume"], out.inputs["Volume"])
    obj.data.materials.append(mat)
    return obj


def add_world(args, scene):
    world = bpy.data.worlds.new("volstyle_world")
    scene.world = world
    world.use_nodes = True
    nodes, links = world.node_tree.nodes, world.node_tree.links
    nodes.clear()
    out = nodes.new("ShaderNodeOutputWorld")
    bg = nodes.new("ShaderNodeBackground")
    links.new(bg.outputs["Background"], out.inputs["Surface"])
    if args.env:
        img = bpy.data.images.load(bpy.path.abspath(args.env), check_existing=False)
        img.colorspace_settings.name = "Linear"  # scene-linear Rec.709, as volstyle reads it
        tex = nodes.new("ShaderNodeTexEnvironment")
        tex.image = img
        tex.interpolation = "Linear"  # bilinear between texel centres, like volstyle
        tex.projection = "EQUIRECTANGULAR"
        coord = nodes.new("ShaderNodeTexCoord")
        mapping = nodes.new("ShaderNodeMapping")
        mapping.vector_type = "VECTOR"  # direction: rotation only
        mapping.inputs["Rotation"].default_value = map_from_world(args.up, args.env_rotation).to_euler("XYZ")
        links.new(coord.outputs["Generated"], mapping.inputs["Vector"])
        links.new(mapping.outputs["Vector"], tex.inputs["Vector"])
        links.new(tex.outputs["Color"], bg.inputs["Color"])
        bg.inputs["Strength"].default_value = args.env_intensity
    else:
        c = floats(args.constant, 3, "--constant") if args.constant else [1.0, 1.0, 1.0]
        bg.inputs["Color"].default_value = (c[0], c[1], c[2], 1.0)
        bg.inputs["Strength"].default_value = 1.0
    world.cycles_visibility.camera = True


def add_suns(args, scene):
    for i, text in enumerate(args.sun):
        v = floats(text, 6, "--sun")
        toward = Vector(v[0:3]).normalized()
        irr = v[3:6]
        strength = max(irr)
        light = bpy.data.lights.new(f"volstyle_sun_{i}", type="SUN")
        light.energy = strength  # Cycles sun strength = irradiance (W/m^2) on a surface facing it
        light.color = [c / strength for c in irr] if strength > 0 else (0, 0, 0)
        light.angle = 0.0  # a delta direction, like volstyle's directional light
        light.cycles.cast_shadow = True
        obj = bpy.data.objects.new(light.name, light)
        # A sun shines along its local -Z: +Z points toward the light.
        obj.rotation_euler = toward.to_track_quat("Z", "Y").to_euler()
        scene.collection.objects.link(obj)


def add_camera(args, scene):
    m, fov, width, height = read_camera(args.camera, args.camera_name)
    cam = bpy.data.cameras.new("volstyle_camera")
    cam.type = "PERSP"
    cam.sensor_fit = "VERTICAL"
    cam.angle_y = math.radians(fov)
    cam.shift_x = cam.shift_y = 0.0
    cam.clip_start = 1e-4
    cam.clip_end = 1e7
    obj = bpy.data.objects.new("volstyle_camera", cam)
    scene.collection.objects.link(obj)
    obj.matrix_world = m  # Blender cameras also look down -Z with +Y up
    scene.camera = obj
    scene.render.resolution_x = width
    scene.render.resolution_y = height
    scene.render.resolution_percentage = 100
    scene.render.pixel_aspect_x = scene.render.pixel_aspect_y = 1.0


def configure_render(args, scene):
    scene.render.engine = "CYCLES"
    cy = scene.cycles
    cy.device = "CPU"
    cy.samples = args.samples
    cy.seed = args.seed
    cy.use_adaptive_sampling = False
    cy.use_denoising = False
    bounces = 64 if args.scattering == "multiple" else 0  # 64: converged for clouds of albedo <= 0.95
    cy.max_bounces = bounces
    cy.diffuse_bounces = cy.glossy_bounces = cy.transmission_bounces = 0
    cy.volume_bounces = bounces  # 0: single scattering
    # Cycles wraps a volume object in a boundary mesh; every crossing of it by a
    # shadow ray counts as a transparent bounce. 0 here blocks the sun's shadow
    # rays entirely (measured: no sun in-scatter at all), so allow the maximum.
    cy.transparent_max_bounces = 1024
    cy.sample_clamp_direct = 0.0
    cy.sample_clamp_indirect = 0.0
    cy.caustics_reflective = cy.caustics_refractive = False
    cy.pixel_filter_type = "BOX"
    cy.filter_width = 0.01     # every sample through the pixel centre
    cy.volume_step_rate = args.step_rate
    cy.volume_max_steps = 100000
    scene.render.film_transparent = False  # the background is part of volstyle's pixel
    if args.threads > 0:
        scene.render.threads_mode = "FIXED"
        scene.render.threads = args.threads
    vs = scene.view_settings
    vs.view_transform = "Standard"
    vs.look = "None"
    vs.exposure = 0.0
    vs.gamma = 1.0
    scene.display_settings.display_device = "sRGB"
    st = scene.render.image_settings
    st.file_format = "OPEN_EXR"
    st.color_mode = "RGBA"
    st.color_depth = "32"
    st.exr_codec = "ZIP"
    scene.render.use_file_extension = False
    scene.render.filepath = bpy.path.abspath(args.out)


def main():
    args = parse_args()
    scene = bpy.context.scene
    clear_scene()
    add_volume(args, scene)
    add_world(args, scene)
    add_suns(args, scene)
    add_camera(args, scene)
    configure_render(args, scene)
    bpy.ops.render.render(write_still=True)
    print(f"volstyle recipe: wrote {args.out} ({scene.render.resolution_x}x{scene.render.resolution_y}, "
          f"{args.samples} samples, emission={args.emission})")


if __name__ == "__main__":
    try:
        main()
    except SystemExit as e:
        if e.code not in (0, None):
            print(f"error: {e.code}", file=sys.stderr)
            sys.exit(2)
        raise
