// The double-precision CPU twin of the device operators: the same model, the
// same quadrature, the same basis functions, written for clarity. Tests hold the
// device kernels (shaders/ray_march.comp, shaders/inscatter.comp) against it, and
// accuracy charts use it as the reference.
//
// Forward (W, render) and adjoint (Wᵀ) share one march, `marchPixel`, exactly as
// the two shader variants share one source.
#pragma once

#include "operators/march_settings.hpp"
#include "operators/multiple_scattering.hpp"
#include "operators/refraction.hpp"
#include "scene/camera.hpp"
#include "scene/lighting.hpp"
#include "volume/medium.hpp"

#include <array>
#include <memory>
#include <optional>
#include <vector>

namespace volstyle {

class CpuTwin {
 public:
  CpuTwin(const Medium& medium, const EnvironmentMap& env, std::vector<Camera> views, MarchSettings settings);

  size_t pixelCount() const { return pixelCount_; }
  size_t residualSize() const { return pixelCount_ * kPixelComponents; }
  size_t unknownSize(Linearisation l) const { return medium_.grid.slotCount() * 3 * unknownBlocks(l); }
  const std::vector<Camera>& views() const { return views_; }

  // Storage precision (settings.storage) is modelled, not imitated: a field stored as
  // fp16 on the device is read here rounded to half exactly as the device rounds it
  // (roundToHalf), everything else stays double. Lscat is computed in double and then
  // rounded like the device's fp32 sum (float, then half); setInscatter rounds alike;
  // applyW reads x rounded to half when storage.unknown is fp16.

  // Lscat per slot (RGB) from the given light directions; also kept for later calls.
  // With an anisotropic phase (medium.anisotropy != 0) one field per view, view
  // after view, each for the direction from the view's centre through the voxel
  // (as DeviceScene::computeInscatter with these views as its viewers).
  // Isotropic media also keep the incident light's first moment (inscatterMoment,
  // as DeviceScene::computeInscatter's `moment`).
  const std::vector<double>& computeInscatter(const std::vector<LightDirection>& lights);
  const std::vector<double>& inscatterMoment() const { return moment_; }
  void setInscatter(std::vector<double> lscat);  // every field, as computeInscatter lays them out
  // Adds the orders of scattering beyond the first to every field, as
  // DeviceScene::setMultipleScattering adds them to a scene without orders.
  void addScatteringOrders(const std::vector<double>& beyondSingle, const std::vector<double>& moment);
  // One order of scattering, as DeviceScene::gatherScattered: per slot, the sum
  // over directions of weight * sum_j T_j alpha_j J(x_j), J = `source` (RGB per
  // slot) through its lobe `sourceLobe` (or isotropic when empty), and the
  // gathered light's first moment.
  GatheredOrder gatherScattered(const std::vector<LightDirection>& directions, const std::vector<double>& source,
                                const std::vector<double>& sourceLobe = {}) const;
  const std::vector<double>& inscatter() const { return lscat_; }
  bool viewDependent() const { return medium_.anisotropic(); }

  // Full render of every view: RGB radiance and transmittance per pixel.
  std::vector<double> render() const;
  // y = W x and x = Wᵀ y for one linearisation (sizes: residualSize / unknownSize).
  std::vector<double> applyW(Linearisation l, const std::vector<double>& x) const;
  std::vector<double> applyWt(Linearisation l, const std::vector<double>& y) const;

 private:
  struct Tap {
    uint32_t slot;
    double weight;
  };
  struct Taps {
    std::array<Tap, 8> tap;
    int count = 0;
  };
  // Visits every sample of pixel `pixel`'s ray: visit(taps, wT, ds) where wT = T_j alpha_j.
  // Returns the final transmittance; `exitDirWorld` (optional) receives the
  // direction the ray leaves in (bent by refraction, else the camera ray's).
  template <class Visit>
  double marchPixel(size_t view, int px, int py, bool needsTransmittance, Visit&& visit,
                    glm::dvec3* exitDirWorld = nullptr) const;
  void basisTaps(glm::dvec3 p, Taps& out) const;
  double sampleScalar(const VoxelField& f, const Taps& t) const;
  glm::dvec3 sampleRGB(const std::vector<double>& f, size_t base, const Taps& t) const;
  glm::dvec3 sampleRGB(const VoxelField& f, const Taps& t) const;

  // The fields as stored: medium_ itself, or a copy rounded to half where storage says fp16.
  const Medium& fields() const { return stored_ ? *stored_ : medium_; }
  void roundInscatterToStorage();
  // Where view `view`'s in-scatter field starts in lscat_.
  size_t inscatterBase(size_t view) const { return viewDependent() ? view * medium_.grid.slotCount() * 3 : 0; }

  const Medium& medium_;
  std::unique_ptr<Medium> stored_;
  const EnvironmentMap& env_;
  std::vector<Camera> views_;
  std::vector<size_t> pixelOffset_;
  size_t pixelCount_ = 0;
  MarchSettings settings_;
  std::vector<double> lscat_;
  std::vector<double> moment_;  // isotropic media: the incident light's first moment per slot (world)
  std::optional<RefractionGeometry> refraction_;  // curved camera rays (refraction.hpp) when the medium has an index field
};

}  // namespace volstyle
