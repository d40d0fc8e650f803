// The medium and its lighting on the device: sparse topology, per-voxel fields
// and the environment map, in buffers the operators address directly.
#pragma once

#include "operators/half_packer.hpp"
#include "operators/march_settings.hpp"
#include "scene/camera.hpp"
#include "scene/lighting.hpp"
#include "vk/buffer.hpp"
#include "vk/kernel.hpp"
#include "volume/medium.hpp"

#include <volstyle/gpu_layout.h>

#include <map>
#include <memory>
#include <vector>

namespace volstyle {

class TexelViews;

class DeviceScene {
 public:
  // `storage`: which fields are stored as packed halves (its `unknown` member is
  // the RayOperator's business); default all fp32.
  DeviceScene(const vk::Context& ctx, const Medium& medium, const EnvironmentMap& env, StoragePrecision storage = {});
  ~DeviceScene();

  const vk::Context& context() const { return ctx_; }
  const SparseGrid& grid() const { return grid_; }
  const EnvironmentMap& environment() const { return env_; }
  size_t slotCount() const { return grid_.slotCount(); }
  const StoragePrecision& storage() const { return storage_; }
  // Bytes of the four march-read fields as stored (sigma_t, emission, albedo, in-scatter).
  size_t fieldBytes() const { return sigmaT.size() + emission.size() + albedo.size() + lscat.size(); }

  void uploadAlbedo(const VoxelField& rho);
  void uploadEmission(const VoxelField& le);
  void uploadSigmaT(const VoxelField& sigma);

  // Lscat for every stored voxel from `lights`, on the device. Isotropic media
  // (medium.anisotropy == 0) have one field, whatever `viewers` says. With a
  // Henyey-Greenstein phase the light a voxel sends toward a camera depends on
  // where the camera is, so there is one field per viewer, evaluated for the
  // direction from the viewer's centre through the voxel (docs/DESIGN.md "Phase").
  // `moment` (isotropic scenes only): receives the incident light's first moment
  // per colour channel (Σ radiance × unit world direction toward the light): a
  // plane of 3 floats per slot for R, then G, then B; from it the orders of
  // scattering make the next order's phase lobes.
  void computeInscatter(const std::vector<LightDirection>& lights, const MarchSettings& settings,
                        const std::vector<Camera>& viewers = {}, std::vector<float>* moment = nullptr);
  // One order of scattering (engine/operators/multiple_scattering.hpp): for every
  // slot x, sum over `directions` k of weight_k * sum_j T_j alpha_j J(x_j) along
  // the ray from x, J = `source` (3 floats per slot, the radiance the medium
  // sends out), with the shadow rays' step. `sourceLobe` (planes as the moment's,
  // or empty: isotropic) is J's Henyey-Greenstein lobe per channel as its
  // mean-cosine vector (world, toward where J's light came from): then J is
  // sent through it toward each direction on the host (sendThroughLobes) and
  // gathered one direction per dispatch. Returned, not stored; `moment`
  // receives the gathered light's first moment as computeInscatter's.
  std::vector<float> gatherScattered(const std::vector<LightDirection>& directions, const std::vector<float>& source,
                                     const std::vector<float>& sourceLobe, const MarchSettings& settings,
                                     std::vector<float>* moment = nullptr);
  // The orders of scattering beyond the first (ScatteringOrders::beyondSingle,
  // 3 per slot, and beyondSingleMoment, 9 per slot or empty): added to every
  // in-scatter field now and by every later computeInscatter, replacing those
  // set before. With an anisotropic phase and a moment, each viewer's field
  // gains each channel through the phase lobe of mean cosine g × moment /
  // radiance toward that viewer (docs/DESIGN.md "Multiple scattering"), else
  // as they are.
  // uploadSigmaT drops them (they depend on the extinction).
  void setMultipleScattering(const std::vector<double>& beyondSingle, const std::vector<double>& moment = {});
  // Lscat as the march reads it (widened from halves when stored as fp16): every
  // field, viewer after viewer (slotCount * 3 floats each).
  std::vector<float> downloadInscatter() const;

  // Whether the in-scatter depends on the viewer (anisotropic phase): then each
  // view's march, gather and texel views read its own field.
  bool viewDependent() const { return anisotropy_ != 0.0 || anisotropyField_.valid(); }
  double anisotropy() const { return anisotropy_; }
  size_t inscatterFieldCount() const { return viewerPositions_.empty() ? 1 : viewerPositions_.size(); }
  bool holdsMultipleScattering() const { return !beyondSingle_.empty(); }
  // The field a camera reads: 0 when isotropic (or not computed yet), else the
  // viewer at the camera's position (std::logic_error when computeInscatter was
  // not given that camera).
  size_t inscatterFieldOf(const Camera& cam) const;
  // View-dependent scenes: whether every camera has its field; if not,
  // computeInscatter again, with the lights and settings of the last call, for
  // `cameras` (at most VS_INSCATTER_VIEWS viewers are worth one shadow-ray pass).
  bool hasInscatterFor(const std::vector<Camera>& cameras) const;
  static constexpr size_t kViewersPerPass = 8;  // VS_INSCATTER_VIEWS
  void ensureInscatterFor(const std::vector<Camera>& cameras);
  uint64_t lscatAddress(size_t field) const;
  uint64_t sigmaLscatAddress(size_t field) const;  // 0 where no packed copy exists

  // sigmaT, lscat, emission, albedo: float[] or, per storage(), packed halves (uint[]).
  vk::DeviceBuffer brickTable, brickCoords, sigmaT, lscat, emission, albedo, envMap;
  // VS_OCC_* bits per 4^3 block (gpu_layout.h), recomputed on uploadSigmaT.
  vk::DeviceBuffer occupancy;
  // The dense refractive-index field (refraction.glsl), only when the medium has one.
  vk::DeviceBuffer refractiveIndex;
  bool hasRefraction() const { return refractiveIndex.valid(); }
  // Packed copy (sigma_t, Lscat.rgb) per slot, vec4 (16 bytes a slot), for the fast
  // march's 64-bit loads (sampleSigmaLscat64): rebuilt on uploadSigmaT and after
  // computeInscatter, from the float fields on the host.
  vk::DeviceBuffer sigmaLscat;
  // The occupancy grid as last uploaded (host copy), and a count of sigma_t's
  // uploads (starts at 1): what depends on the extinction (the adjoint gather's
  // sample weights and cells) compares the count it was built for.
  const std::vector<uint32_t>& occupancyHost() const { return occupancyHost_; }
  uint64_t extinctionVersion() const { return extinctionVersion_; }
  // Fraction of blocks whose VS_OCC_EXTINCTION bit is clear: what the fast march may skip.
  double skippableBlockFraction() const { return skippableFraction_; }

  // Texel views of these fields (and of unknown vectors) for the texel-load
  // shaders, shared by every operator on this scene; null when the device or the
  // scene's size does not allow them (texel_views.hpp).
  TexelViews* texelViews();

  // The occupancy grid of `grid` with extinction `sigmaT` (per slot), on the host.
  static std::vector<uint32_t> occupancyGrid(const SparseGrid& grid, const std::vector<float>& sigmaT);

 private:
  void updateOccupancy(const std::vector<float>& sigmaT);
  void uploadField(vk::DeviceBuffer& buf, Precision p, const std::vector<float>& values);
  StoragePrecision storage_;
  std::unique_ptr<HalfPacker> packer_;  // fp16 in-scatter only
  void packSigmaLscat(const std::vector<float>& lscatValues);  // every field's
  void allocateInscatter(size_t fields);
  void addToInscatter(const std::vector<float>& add);
  std::vector<float> beyondSingle_;  // setMultipleScattering's field, or empty
  std::vector<float> beyondMoment_;  // and its first moment, or empty
  // What the orders add to every in-scatter field (fields × slots × 3, or slots × 3 when the same for all).
  std::vector<float> ordersAddition(const std::vector<float>& beyond, const std::vector<float>& moment) const;
  std::vector<float> anisotropyHost_;  // Medium::anisotropyField as uploaded, or empty
  std::vector<gpu::LightSample> lightSamples(const std::vector<LightDirection>& lights) const;
  // shaders/inscatter.comp over every slot, in chunks of lights and submissions;
  // `p` has its outputs (and viewers, source) set, the rest is filled in here.
  // `accumulate`: add to what the outputs hold (else the first light chunk overwrites them).
  void runInscatterKernel(const std::vector<gpu::LightSample>& samples, gpu::InscatterParams p, int mode,
                          const MarchSettings& settings, uint32_t viewerCount, bool accumulate = false);
  size_t findViewer(const Camera& cam) const;  // SIZE_MAX: none at its position
  double anisotropy_ = 0.0;
  vk::DeviceBuffer anisotropyField_;  // g per slot (Medium::anisotropyField), or none
  std::map<std::vector<int32_t>, std::unique_ptr<vk::Kernel>> inscatterKernels_;  // runInscatterKernel's pipelines
  std::vector<LightDirection> lastLights_;  // what the fields were computed from (ensureInscatterFor)
  MarchSettings lastSettings_;
  std::vector<glm::dvec3> viewerPositions_;  // world, one per field; empty when isotropic
  std::vector<float> sigmaHost_;  // sigma_t per slot as last uploaded (for packSigmaLscat)
  std::vector<uint32_t> occupancyHost_;  // what `occupancy` holds
  double skippableFraction_ = 0.0;
  uint64_t extinctionVersion_ = 1;
  std::unique_ptr<TexelViews> texelViews_;
  bool texelViewsChecked_ = false;
  const vk::Context& ctx_;
  SparseGrid grid_;
  EnvironmentMap env_;
};

}  // namespace volstyle
