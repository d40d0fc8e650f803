// The engine-backed executor: runs one resolved job (render or stylize) on the
// Vulkan engine and writes its outputs. It is the only part of jobs/ that links
// the engine (target volstyle_runner), so the spool and spec code stay testable
// without a device.
#pragma once

#include "jobs/executor.hpp"
#include "scene/camera.hpp"
#include "scene/lighting.hpp"

namespace volstyle::jobs {

// Outputs written under outDir (see jobs/README.md, "Outputs"):
//   volume.vdb                      stylized volume (stylize; renders include "volume")
//   views/<view>_original.exr       the input volume rendered from the view
//   views/<view>_result.exr         the result rendered from the view
//   novel/novel_NN.exr              a ring of novel views of the result
//   contact_sheet.png               per view: original | target | result | error x4
//   report.json                     settings, warnings, solver log, metrics, timings
JobExecutor makeEngineExecutor();

// Semantic checks that need to read files: image sizes (OpenImageIO header) and
// the volume's world bounds (OpenVDB grid metadata, no voxels read).
SemanticHooks engineHooks();

// The spec's lighting as the engine takes it: its environment (map file or
// constant radiance, with the volume's up axis) and directional lights.
EnvironmentMap environmentFor(const JobSpec& spec);
std::vector<volstyle::DirectionalLight> lightsFor(const JobSpec& spec);

// The engine camera of a spec camera (either form; row-major camera_to_world).
Camera toCamera(const CameraSpec& camera);

}  // namespace volstyle::jobs
