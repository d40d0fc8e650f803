// The bridge from the job spec's types to the engine's: cameras, lighting,
// ray-marching settings, volume read options, colour spaces, and the semantic
// hooks that let `volstyle validate` check what only the engine can read
// (image sizes, EXR cameras, volume bounds, OCIO colour-space names).
// Part of volstyle_runner: the only jobs/ code that links the engine.
#pragma once

#include "colour/colour_config.hpp"
#include "jobs/spec/spec.hpp"
#include "operators/march_settings.hpp"
#include "scene/camera.hpp"
#include "scene/lighting.hpp"
#include "volume/vdb_io.hpp"

#include <string>
#include <vector>

namespace volstyle::jobs {

// Semantic checks that need to read files: image sizes (OpenImageIO header),
// cameras in EXR headers, the volume's world bounds (OpenVDB grid metadata, no
// voxels read), and the colour-space names of the active OCIO config.
SemanticHooks engineHooks();

// The engine camera of a spec camera: look-at, matrix (row-major
// camera_to_world), either with fov_y or a filmback, or read from an EXR header.
Camera toCamera(const CameraSpec& camera);

// The OCIO colour space (canonical name in `config`) of an image input whose
// spec says `specName`: "" stays "" (the loader uses the file's declaration,
// else the default by sample type); the abstract names "scene_linear" /
// "srgb_texture" become the config's scene_linear role and its sRGB texture space.
std::string colourSpaceIn(const ColourConfig& config, const std::string& specName);

// The spec's lighting as the engine takes it: its environment (map file read in
// its colour space into scene_linear, or constant radiance) with the volume's up
// axis, and directional lights. Warnings (non-finite texels...) are appended.
EnvironmentMap environmentFor(const JobSpec& spec, const ColourConfig& config,
                              std::vector<std::string>* warnings = nullptr);
std::vector<volstyle::DirectionalLight> lightsFor(const JobSpec& spec);

MarchSettings marchSettingsFor(const RenderSettings& render);
VdbReadOptions vdbReadOptionsFor(const JobSpec& spec);
volstyle::UpAxis upAxisOf(const JobSpec& spec);

}  // namespace volstyle::jobs
