#include "solve/device_space.hpp"

#include <volstyle/gpu_layout.h>

#include <cmath>
#include <stdexcept>

namespace volstyle::solve {

DeviceSpace::DeviceSpace(RayOperator& op, Linearisation lin, std::span<const float> lower, std::span<const float> upper)
    : op_(op),
      lin_(lin),
      // The naive reference path keeps the vector work in compute kernels too, so the
      // benchmark's side-by-side "before" includes lavapipe's cost for it.
      vectors_(op.scene().context(), op.settings().naive ? VectorExecution::Device : VectorExecution::Auto),
      laplacian_(op.scene().context(), "laplacian", {}, sizeof(gpu::LaplacianPush)) {
  const size_t n = op_.unknownSize(lin_);
  if (lower.size() != n || upper.size() != n) throw std::invalid_argument("DeviceSpace: bound vectors of the wrong size");
  lower_ = vk::DeviceBuffer(op_.scene().context(), n * 4, "lower bounds");
  upper_ = vk::DeviceBuffer(op_.scene().context(), n * 4, "upper bounds");
  lower_.upload(lower.data(), n * 4);
  upper_.upload(upper.data(), n * 4);
}

DeviceSpace::Vec DeviceSpace::make(size_t n, const char* label) {
  Vec v{vk::DeviceBuffer(op_.scene().context(), n * sizeof(float), label), n};
  v.buffer.fillZero();
  return v;
}

DeviceSpace::Vec DeviceSpace::unknown() { return make(op_.unknownSize(lin_), "unknown vector"); }
DeviceSpace::Vec DeviceSpace::residual() { return make(op_.residualSize(), "residual vector"); }

DeviceSpace::Vec DeviceSpace::unknownFrom(std::span<const float> values) {
  Vec v = unknown();
  if (values.size() != v.size) throw std::invalid_argument("unknownFrom: wrong size");
  v.buffer.upload(values.data(), values.size() * 4);
  return v;
}

DeviceSpace::Vec DeviceSpace::residualFrom(std::span<const float> values) {
  Vec v = residual();
  if (values.size() != v.size) throw std::invalid_argument("residualFrom: wrong size");
  v.buffer.upload(values.data(), values.size() * 4);
  return v;
}

std::vector<float> DeviceSpace::download(const Vec& v) const {
  std::vector<float> out(v.size);
  v.buffer.download(out.data(), v.size * 4);
  return out;
}

void DeviceSpace::applyW(const Vec& x, Vec& y) { op_.applyW(lin_, x.buffer, y.buffer); }
void DeviceSpace::applyWt(const Vec& r, Vec& x) { op_.applyWt(lin_, r.buffer, x.buffer); }
void DeviceSpace::applyWSparse(const Vec& x, Vec& y) { op_.applyWSparse(lin_, x.buffer, y.buffer); }
bool DeviceSpace::sparseWPays() const { return op_.sparseWPays(lin_); }

void DeviceSpace::applyLaplacian(const Vec& x, Vec& y) {
  const auto& scene = op_.scene();
  const SparseGrid& g = scene.grid();
  if (vectors_.onHost()) {
    // laplacian.comp as a host loop (see VectorExecution for why), same sums in the same order.
    const size_t slots = g.slotCount();
    if (neighbours_.empty()) {
      neighbours_.resize(slots * 6);
      const glm::ivec3 step[6] = {{1, 0, 0}, {-1, 0, 0}, {0, 1, 0}, {0, -1, 0}, {0, 0, 1}, {0, 0, -1}};
      for (uint32_t s = 0; s < slots; ++s) {
        const glm::ivec3 v = g.voxelOfSlot(s);
        for (int k = 0; k < 6; ++k) neighbours_[size_t(s) * 6 + k] = g.slot(v + step[k]);
      }
    }
    const float* xv = x.buffer.view<const float>().data();
    float* yv = y.buffer.view<float>().data();
    for (int b = 0; b < unknownBlocks(lin_); ++b) {
      const size_t base = size_t(b) * slots * 3;
      for (size_t s = 0; s < slots; ++s) {
        const uint32_t* nb = &neighbours_[s * 6];
        for (int c = 0; c < 3; ++c) {
          const float xi = xv[base + s * 3 + c];
          float sum = 0.0f;
          for (int k = 0; k < 6; ++k)
            if (nb[k] != kInvalidSlot) sum += xi - xv[base + size_t(nb[k]) * 3 + c];
          yv[base + s * 3 + c] = sum;
        }
      }
    }
    return;
  }
  gpu::LaplacianPush p{scene.brickTable.address(), scene.brickCoords.address(), x.buffer.address(), y.buffer.address(),
                       {g.dims().x, g.dims().y, g.dims().z, 0}, {g.brickDims().x, g.brickDims().y, g.brickDims().z, 0},
                       uint32_t(g.slotCount()), 3u, uint32_t(unknownBlocks(lin_)), 0u};
  scene.context().submitAndWait([&](const ::vk::raii::CommandBuffer& cmd) {
    vk::Recorder r(cmd);
    r.dispatch1D(laplacian_, p, g.slotCount(), 64);
    r.finish();
  });
}

void DeviceSpace::dots(std::span<const DotPair<Vec>> pairs, std::span<double> results) {
  std::vector<DeviceVectors::DotPair> device;
  for (const auto& p : pairs) device.push_back({&p.first->buffer, &p.second->buffer, p.first->size});
  vectors_.dots(device, results);
}

void DeviceSpace::axpby(double alpha, const Vec& x, double beta, Vec& y) { vectors_.axpby(alpha, x.buffer, beta, y.buffer, y.size); }
void DeviceSpace::mul(const Vec& d, Vec& y) { vectors_.mul(d.buffer, y.buffer, y.size); }
void DeviceSpace::copy(const Vec& src, Vec& dst) { vectors_.axpby(1.0, src.buffer, 0.0, dst.buffer, dst.size); }
void DeviceSpace::project(Vec& y) { vectors_.clamp(y.buffer, lower_, upper_, y.size); }

void DeviceSpace::freeVariables(const Vec& x, const Vec& gradient, Vec& isFree) {
  vectors_.freeVariables(x.buffer, gradient.buffer, isFree.buffer, lower_, upper_, x.size);
}

void DeviceSpace::interiorVariables(const Vec& x, Vec& isInterior) {
  vectors_.interiorVariables(x.buffer, isInterior.buffer, lower_, upper_, x.size);
}

double DeviceSpace::maxStep(const Vec& x, const Vec& d) { return vectors_.maxStep(x.buffer, d.buffer, lower_, upper_, x.size); }

bool DeviceSpace::allFinite(const Vec& x) {
  // Any NaN or Inf makes the sum of squares non-finite.
  return std::isfinite(vectors_.dot(x.buffer, x.buffer, x.size));
}

}  // namespace volstyle::solve
