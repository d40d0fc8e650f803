#pragma once
// The job spec (schema_version 1.x): typed structs, parsing and validation.
//
// jobs/schema/job.schema.json is the documented source of every field; this
// header mirrors it. Parsing runs in layers, and reports ALL errors at once:
//
//   1. JSON syntax (line and column), duplicate keys;
//   2. schema_version major check (only major 1 is read);
//   3. the JSON Schema (valijson), errors rewritten as pointer + expected + found;
//   4. semantic checks the schema cannot express: views for stylize, unique
//      view names, degenerate cameras, unknown colour spaces, input files that
//      do not exist (exit code 3 rather than 2), and -- when the caller supplies
//      the hooks -- image size vs camera resolution and cameras that cannot
//      see the volume.
//
// Relative paths. Every relative path in a spec resolves against a *base
// directory* chosen by the command, never against the spec file's location
// (which changes when the spool moves a job around): `--base DIR` of
// `volstyle run` / `validate` / `submit` / `serve`, default the current working
// directory of that command. `submit` enqueues the RESOLVED spec (absolute
// paths, defaults filled in), so a queued job no longer depends on where it was
// submitted from. The default output directory is "<base>/out/<job_id>".
//
// Coordinates. All positions and directions are in the volume file's world
// space. Camera space is +x right, +y up, looking along -z; camera_to_world is
// row-major and maps camera-space column vectors to world space.

#include <array>
#include <filesystem>
#include <functional>
#include <optional>
#include <string>
#include <string_view>
#include <utility>
#include <vector>

#include <nlohmann/json.hpp>

namespace volstyle::jobs {

using Vec3 = std::array<double, 3>;
using Rgb = std::array<double, 3>;
using Mat4 = std::array<double, 16>;  ///< row-major 4x4

inline constexpr int kSchemaMajor = 1;
inline constexpr int kSchemaMinor = 1;
inline constexpr std::string_view kSchemaVersion = "1.1";

/// Largest magnitude of any number in a spec. Radiances, scales, positions and
/// weights are multiplied together and squared over every pixel (in fp32 on
/// the device, in double on the host): 1e308 in an irradiance validated, ran
/// the whole job and failed at the end with a NaN tolerance. Each factor at
/// most 1e12 keeps radiance squared times any pixel count below fp32's
/// 3.4e38; physical units stay inside (the sun is ~1.6e9 cd/m^2).
inline constexpr double kMaxSpecMagnitude = 1e12;

enum class Task { Stylize, Render };
enum class UpAxis { Y, Z };

struct VolumeSpec {
  std::filesystem::path file;
  std::string densityGrid = "density";
  std::optional<std::string> albedoGrid;
  std::optional<std::string> emissionGrid;
  std::optional<std::string> refractiveIndexGrid;  ///< scalar grid with the refractive index n: camera rays bend (march only)
  std::optional<std::string> anisotropyGrid;  ///< scalar grid with the phase's g per voxel, replacing medium.anisotropy
  double densityScale = 1.0;
  UpAxis upAxis = UpAxis::Y;

  bool operator==(const VolumeSpec&) const = default;
};

/// Medium properties used where the volume has no albedo / emission grid.
struct MediumSpec {
  Rgb albedo{0.8, 0.8, 0.8};
  Rgb emission{0.0, 0.0, 0.0};
  double anisotropy = 0.0;  ///< Henyey-Greenstein g in (-1, 1); 0 isotropic (then one in-scatter field for all views)

  bool operator==(const MediumSpec&) const = default;
};

struct EnvironmentSpec {
  std::filesystem::path file;
  std::string colorspace;  ///< "" = the file's declaration, else by sample type (as for targets)
  double intensity = 1.0;
  double rotationDeg = 0.0;

  bool operator==(const EnvironmentSpec&) const = default;
};

struct DirectionalLight {
  Vec3 direction{0.0, 1.0, 0.0};  ///< from the scene toward the light; not necessarily unit length
  Rgb irradiance{1.0, 1.0, 1.0};

  bool operator==(const DirectionalLight&) const = default;
};

struct LightingSpec {
  std::optional<EnvironmentSpec> environment;  ///< absent: constant environment
  Rgb constantRadiance{1.0, 1.0, 1.0};
  std::vector<DirectionalLight> directional;
  int lightDirections = 256;

  bool operator==(const LightingSpec&) const = default;
};

/// Lens given as a filmback (USD / Houdini / Maya style): focal length and film
/// aperture in the same unit (mm in Houdini, Maya and Blender; tenths of a scene
/// unit in USD), so only their ratio matters. The horizontal aperture spans the
/// image width; fov_y follows from it and the resolution.
struct FilmbackSpec {
  double focalLength = 50.0;
  double horizontalAperture = 36.0;
  std::optional<double> verticalAperture;  ///< checked against the resolution's aspect

  bool operator==(const FilmbackSpec&) const = default;
};

struct CameraSpec {
  enum class Form { LookAt, Matrix, FromExr };
  Form form = Form::LookAt;
  // Form::LookAt
  Vec3 position{0.0, 0.0, 5.0};
  Vec3 lookAt{0.0, 0.0, 0.0};
  Vec3 up{0.0, 1.0, 0.0};  ///< resolved: defaults to the volume's up axis
  // Form::Matrix
  Mat4 cameraToWorld{1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1};
  // Form::FromExr: the camera of a render, from the EXR's worldToCamera /
  // worldToNDC attributes. When the engine's hook read them at validation time,
  // cameraToWorld, fovYDeg, width and height hold what they say (otherwise
  // width = height = 0); the job itself reads the file again when it runs.
  std::filesystem::path exrFile;
  // LookAt and Matrix: the lens, as fov_y_deg or as a filmback (then fovYDeg is
  // resolved from it).
  std::optional<FilmbackSpec> filmback;
  double fovYDeg = 45.0;
  int width = 512;
  int height = 512;

  /// Camera-to-world matrix for any form (row-major; camera looks along -z).
  /// For Form::LookAt it is the orthonormal frame built from position/look_at/up.
  Mat4 worldFromCamera() const;
  /// False for a FromExr camera whose file could not be read at validation time.
  bool resolved() const { return width > 0 && height > 0; }

  /// A FromExr camera equals another when it names the same file (what it read
  /// from the file is not part of the spec).
  bool operator==(const CameraSpec& o) const {
    if (form != o.form) return false;
    if (form == Form::FromExr) return exrFile == o.exrFile;
    return position == o.position && lookAt == o.lookAt && up == o.up && cameraToWorld == o.cameraToWorld &&
           filmback == o.filmback && fovYDeg == o.fovYDeg && width == o.width && height == o.height;
  }
};

/// fov_y (degrees) of a filmback for an image of width x height: the horizontal
/// aperture spans the width. (Camera::fromFilmback in the engine uses the same
/// rule; tests/integration checks that they agree.)
double fovYDegFromFilmback(const FilmbackSpec& filmback, int width, int height);

struct TargetSpec {
  std::filesystem::path file;
  std::string colorspace;  ///< as given; "" = the file's declaration, else by sample type (float: scene_linear, 8/16-bit: sRGB texture)

  bool operator==(const TargetSpec&) const = default;
};

struct WeightSpec {
  enum class Kind { Alpha, None, Image };
  // "none" unless the spec says: a painting over a volstyle render keeps that
  // render's alpha (1 - transmittance), which is coverage, not confidence;
  // weighting by it ignores paint over empty space. Schema 1.0 specs that do
  // not say keep 1.0's default, "alpha".
  Kind kind = Kind::None;
  std::filesystem::path file;  ///< Kind::Image only

  bool operator==(const WeightSpec&) const = default;
};

struct ViewSpec {
  std::string name;
  CameraSpec camera;
  std::optional<TargetSpec> target;  ///< required for Task::Stylize
  WeightSpec weight;

  bool operator==(const ViewSpec&) const = default;
};

enum class Unknowns { Emission, Albedo, EmissionAlbedo, Extinction };
enum class SolveMethod { Bounded, Cgls, CglsClamp };
/// When report.json and the log say why the residual is not zero (engine/stylize/residual_causes.hpp).
enum class ExplainResidual { Auto, Always, Never };

/// How regularisation weights are read (engine/stylize/stylize.hpp
/// StylizeSettings::RegularisationScale): relative to the data term's
/// curvature ("data", the default from schema 1.1 on) or as absolute factors
/// of the sums of squares ("absolute", what schema 1.0 meant).
enum class RegularizationScale { Data, Absolute };

/// Defaults (data scale) from volstyle_bench_regularization on consistent
/// recovery problems, clean and with 2 % noise (docs/ACCURACY.md): of the
/// weights swept, the Laplacian at 2^-6 had the smallest worst-case ratio to
/// the best weight of each problem (held-out views within 1.2x on all ten);
/// any prior toward the start only pulled the answer back.
struct RegularizationSpec {
  double laplacian = 0.015625;     ///< 2^-6 of the data term's curvature
  double magnitude = 0.0;
  double prior = 0.0;
  std::optional<double> priorValue;  ///< nullopt = "original" (the input volume's values)
  RegularizationScale scale = RegularizationScale::Data;

  bool operator==(const RegularizationSpec&) const = default;
};

struct MaskSpec {
  CameraSpec camera;
  std::filesystem::path file;

  bool operator==(const MaskSpec&) const = default;
};

struct SolveSpec {
  Unknowns unknowns = Unknowns::EmissionAlbedo;
  SolveMethod method = SolveMethod::Bounded;
  // A cap: the stop rules end a solve (tolerance, the model's error,
  // target_noise);
  // schema 1.0 specs that do not say keep 1.0's 20.
  int maxIterations = 200;
  double tolerance = 1e-3;
  double targetNoise = 0.0;  ///< noise σ per pixel channel of the paintings; > 0 stops at the noise level
  ExplainResidual explainResidual = ExplainResidual::Auto;  ///< auto = when the painting is not reached
  RegularizationSpec regularization;
  std::vector<MaskSpec> masks;
  Rgb qo{0.0, 0.0, 0.0};  ///< constant medium radiance for Unknowns::Extinction

  bool operator==(const SolveSpec&) const = default;
};

enum class Basis { Trilinear, Box };
enum class Precision { Fp32, Fp16 };
enum class Traversal { March, Exact };  ///< equal-step ray march | exact cell walk (engine/operators/traversal.hpp)
/// single scattering | all orders (engine/operators/multiple_scattering.hpp) | multiple where it is above render.accuracy
enum class Scattering { Single, Multiple, Auto };

struct RenderSettings {
  double stepsPerVoxel = 2.0;
  Basis basis = Basis::Trilinear;
  Traversal traversal = Traversal::March;
  Precision precision = Precision::Fp32;
  double earlyTerminationTransmittance = 0.0;  ///< 0 = off
  // Automatic settings (render.auto, jobs/README.md "Automatic settings",
  // engine/stylize/auto_settings.hpp): the runner picks the cheapest steps per
  // voxel, light directions, early-termination threshold and solve grid that
  // meet `accuracy`; a field the spec gives explicitly is kept as given.
  bool automatic = true;
  double accuracy = 0.01;   ///< requested relative RMS error of the forward render
  int solveCoarsening = 1;  ///< solve on a grid this many times coarser (1 = the input grid)
  /// Solve on a grid this many times finer per axis (1, 2 or 4; not chosen by
  /// auto): for paint finer than a voxel; the result volume is that grid.
  int solveRefinement = 1;
  Scattering scattering = Scattering::Auto;
  /// With `automatic`: JSON pointers of the auto-chosen fields (kAutoFields)
  /// kept as given: render.pinned when the spec has it (resolved specs do),
  /// else the ones the spec gives; empty when `automatic` is off.
  std::vector<std::string> pinned;
  bool isPinned(std::string_view pointer) const;

  bool operator==(const RenderSettings&) const = default;
};

/// The fields render.auto chooses, as JSON pointers; one the spec gives is pinned.
inline constexpr std::array<std::string_view, 5> kAutoFields{
    "/render/steps_per_voxel", "/lighting/light_directions", "/render/early_termination_transmittance",
    "/render/precision", "/render/solve_coarsening"};

enum class RenderKind { Targets, Novel, Volume };

struct NovelViewsSpec {
  int count = 8;
  double elevationDeg = 20.0;
  double distanceScale = 1.0;

  bool operator==(const NovelViewsSpec&) const = default;
};

struct OutputsSpec {
  std::filesystem::path directory;  ///< resolved: absolute; default <base>/out/<job_id>
  std::vector<RenderKind> renders{RenderKind::Targets, RenderKind::Novel, RenderKind::Volume};
  NovelViewsSpec novelViews;

  bool wants(RenderKind k) const;

  bool operator==(const OutputsSpec&) const = default;
};

/// A resolved job: defaults filled in, every path absolute.
struct JobSpec {
  std::string schemaVersion{kSchemaVersion};  ///< resolved: always kSchemaVersion
  std::string jobId;
  Task task = Task::Stylize;
  std::optional<int> frame;
  /// Frame range of a frame job ("1-100x2"; an integer is kept as its text).
  /// Its paths then hold frame patterns; jobs/farm/frame_jobs.hpp makes the job of
  /// one frame. Exclusive with `frame`.
  std::optional<std::string> frames;
  std::string device = "auto";
  bool allowCpuFallback = true;
  VolumeSpec volume;
  MediumSpec medium;
  LightingSpec lighting;
  std::vector<ViewSpec> views;
  std::optional<SolveSpec> solve;  ///< present exactly for Task::Stylize
  RenderSettings render;
  OutputsSpec outputs;

  bool operator==(const JobSpec&) const = default;
};

// ----- diagnostics -------------------------------------------------------------

struct Diagnostic {
  enum class Severity { Error, Warning };
  /// Which exit code an error maps to: Invalid -> 2, MissingInput -> 3.
  enum class Kind { Invalid, MissingInput };

  Severity severity = Severity::Error;
  Kind kind = Kind::Invalid;
  std::string file;      ///< display name of the spec, e.g. "cloud.json"
  std::string pointer;   ///< JSON pointer of the field; "" = the whole document
  std::string expected;  ///< what was expected ("" if not applicable)
  std::string found;     ///< what was found ("" if not applicable)
  std::string message;   ///< full text, e.g. "file not found: shots/v1.exr"

  /// "cloud.json: /views/1/target/file: file not found: shots/v1.exr"
  /// (warnings get "warning: " before the message; an empty pointer is omitted).
  std::string format() const;
  nlohmann::json toJson() const;
};

struct ValidationReport {
  std::vector<Diagnostic> diagnostics;  ///< errors and warnings, in document order

  bool ok() const;  ///< no errors (warnings allowed)
  std::size_t errorCount() const;
  /// 0 if ok, 2 if any Invalid error, else 3 (only missing inputs).
  int exitCode() const;
  /// One diagnostic per line.
  std::string format() const;
  nlohmann::json toJson() const;
};

// ----- hooks for checks that need the engine -----------------------------------

struct Bounds3 {
  Vec3 min;
  Vec3 max;
};

struct ExrCameraResult {
  std::optional<CameraSpec> camera;  ///< Form::Matrix with fov and resolution
  std::string error;                 ///< why not, when camera is empty
};

/// Optional callbacks for semantic checks that need to read images or volumes.
/// Each may return std::nullopt when it cannot tell (the check is then skipped).
struct SemanticHooks {
  /// Pixel size {width, height} of an image file.
  std::function<std::optional<std::pair<int, int>>(const std::filesystem::path&)> imageSize;
  /// World-space bounding box of the volume's active voxels.
  std::function<std::optional<Bounds3>(const VolumeSpec&)> volumeBounds;
  /// The camera an EXR's worldToCamera / worldToNDC attributes describe, as a
  /// matrix camera (cameraToWorld, fovYDeg, width, height); or why there is none.
  std::function<ExrCameraResult(const std::filesystem::path&)> exrCamera;
  /// Colour-space names (spaces, aliases, roles) the active OCIO config accepts;
  /// when unset, knownColorSpaces() is used.
  std::function<std::vector<std::string>()> colourSpaceNames;
};

struct ParseOptions {
  /// Base directory for relative paths; empty = the current working directory.
  std::filesystem::path base;
  /// Check that input files exist (off for specs that name files produced later).
  bool checkFiles = true;
  SemanticHooks hooks;
};

struct ParseResult {
  std::optional<JobSpec> spec;  ///< set iff report.ok()
  ValidationReport report;
};

/// Parse and validate a spec file. The display name in diagnostics is the
/// path as given.
ParseResult parseJobFile(const std::filesystem::path& file, const ParseOptions& options = {});
/// Parse and validate JSON text; `displayName` prefixes every diagnostic.
ParseResult parseJobText(std::string_view text, const std::string& displayName, const ParseOptions& options = {});
/// Validate an already parsed document.
ParseResult parseJobJson(const nlohmann::json& document, const std::string& displayName,
                         const ParseOptions& options = {});

/// The resolved spec as JSON (every field, defaults filled in, absolute paths).
/// It validates against the schema and parses back to an equal JobSpec.
nlohmann::json toJson(const JobSpec& spec);

/// The embedded job schema (draft-07).
const nlohmann::json& jobSchema();

/// Colour-space names accepted in views[].target.colorspace (compared
/// case-insensitively). One function on purpose: it will be replaced by the
/// OpenColorIO config's list.
const std::vector<std::string>& knownColorSpaces();
/// "scene_linear" for .exr/.hdr, "srgb_texture" for .png/.jpg/.jpeg/.tif/.tiff,
/// std::nullopt for anything else.
std::optional<std::string> defaultColorSpaceFor(const std::filesystem::path& file);

std::string_view toString(Task);
std::string_view toString(UpAxis);
std::string_view toString(Unknowns);
std::string_view toString(SolveMethod);
std::string_view toString(ExplainResidual);
std::string_view toString(Basis);
std::string_view toString(Precision);
std::string_view toString(Traversal);
std::string_view toString(Scattering);
std::string_view toString(RenderKind);
std::string_view toString(RegularizationScale);

}  // namespace volstyle::jobs
