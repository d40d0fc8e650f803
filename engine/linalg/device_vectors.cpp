#include "linalg/device_vectors.hpp"

#include <volstyle/gpu_layout.h>

#include <algorithm>
#include <limits>
#include <vector>

namespace volstyle {

namespace {
constexpr uint32_t kOpsGroup = 256;
constexpr size_t kPerGroup = VS_DOT_GROUP * VS_DOT_PER_THREAD;
}  // namespace

namespace {
const float* in(const vk::DeviceBuffer& b) { return b.view<const float>().data(); }
float* out(vk::DeviceBuffer& b) { return b.view<float>().data(); }
}  // namespace

DeviceVectors::DeviceVectors(const vk::Context& ctx, VectorExecution execution)
    : ctx_(ctx),
      onHost_(execution == VectorExecution::Host ||
              (execution == VectorExecution::Auto && ctx.selected().type == "cpu")),
      reduce_(ctx, "vector_dot", {}, sizeof(gpu::ReducePush)) {
  for (int32_t code = 0; code <= VS_VOP_INTERIOR; ++code)
    ops_.push_back(std::make_unique<vk::Kernel>(ctx, "vector_ops", std::vector<int32_t>{code}, sizeof(gpu::VectorOpPush)));
}

void DeviceVectors::fill(vk::Recorder& r, vk::DeviceBuffer& y, size_t n, float value) const {
  gpu::VectorOpPush p{0, y.address(), 0, 0, 0, value, 0.0f, uint32_t(n), VS_VOP_FILL};
  r.dispatch1D(op(p.op), p, n, kOpsGroup);
}

void DeviceVectors::axpby(vk::Recorder& r, double alpha, const vk::DeviceBuffer& x, double beta, vk::DeviceBuffer& y,
                          size_t n) const {
  gpu::VectorOpPush p{x.address(), y.address(), 0, 0, 0, float(alpha), float(beta), uint32_t(n), VS_VOP_AXPBY};
  r.dispatch1D(op(p.op), p, n, kOpsGroup);
}

void DeviceVectors::mul(vk::Recorder& r, const vk::DeviceBuffer& d, vk::DeviceBuffer& y, size_t n) const {
  gpu::VectorOpPush p{d.address(), y.address(), 0, 0, 0, 0.0f, 0.0f, uint32_t(n), VS_VOP_MUL};
  r.dispatch1D(op(p.op), p, n, kOpsGroup);
}

void DeviceVectors::clamp(vk::Recorder& r, vk::DeviceBuffer& y, const vk::DeviceBuffer& lower,
                          const vk::DeviceBuffer& upper, size_t n) const {
  gpu::VectorOpPush p{0, y.address(), 0, lower.address(), upper.address(), 0.0f, 0.0f, uint32_t(n), VS_VOP_CLAMP};
  r.dispatch1D(op(p.op), p, n, kOpsGroup);
}

void DeviceVectors::freeVariables(vk::Recorder& r, const vk::DeviceBuffer& x, const vk::DeviceBuffer& g,
                                  vk::DeviceBuffer& isFree, const vk::DeviceBuffer& lower, const vk::DeviceBuffer& upper,
                                  size_t n) const {
  gpu::VectorOpPush p{x.address(), g.address(), isFree.address(), lower.address(), upper.address(), 0.0f, 0.0f,
                      uint32_t(n), VS_VOP_FREE};
  r.dispatch1D(op(p.op), p, n, kOpsGroup);
}

void DeviceVectors::interiorVariables(vk::Recorder& r, const vk::DeviceBuffer& x, vk::DeviceBuffer& isInterior,
                                      const vk::DeviceBuffer& lower, const vk::DeviceBuffer& upper, size_t n) const {
  gpu::VectorOpPush p{x.address(), isInterior.address(), 0, lower.address(), upper.address(), 0.0f, 0.0f, uint32_t(n),
                      VS_VOP_INTERIOR};
  r.dispatch1D(op(p.op), p, n, kOpsGroup);
}

#define VS_SUBMIT(call)                                     \
  ctx_.submitAndWait([&](const ::vk::raii::CommandBuffer& cmd) { \
    vk::Recorder r(cmd);                                    \
    call;                                                   \
    r.finish();                                             \
  })

// Host loops mirror vector_ops.comp op for op (BLAS convention of axpby included).
void DeviceVectors::fill(vk::DeviceBuffer& y, size_t n, float value) const {
  if (!onHost_) return VS_SUBMIT(fill(r, y, n, value));
  std::fill_n(out(y), n, value);
}
void DeviceVectors::axpby(double a, const vk::DeviceBuffer& x, double b, vk::DeviceBuffer& y, size_t n) const {
  if (!onHost_) return VS_SUBMIT(axpby(r, a, x, b, y, n));
  const float fa = float(a), fb = float(b);
  float* yv = out(y);
  if (fa == 0.0f) {
    for (size_t i = 0; i < n; ++i) yv[i] = fb == 0.0f ? 0.0f : fb * yv[i];
    return;
  }
  const float* xv = in(x);
  if (fb == 0.0f)
    for (size_t i = 0; i < n; ++i) yv[i] = fa * xv[i];
  else
    for (size_t i = 0; i < n; ++i) yv[i] = fa * xv[i] + fb * yv[i];
}
void DeviceVectors::mul(const vk::DeviceBuffer& d, vk::DeviceBuffer& y, size_t n) const {
  if (!onHost_) return VS_SUBMIT(mul(r, d, y, n));
  const float* dv = in(d);
  float* yv = out(y);
  for (size_t i = 0; i < n; ++i) yv[i] = dv[i] * yv[i];
}
void DeviceVectors::clamp(vk::DeviceBuffer& y, const vk::DeviceBuffer& lo, const vk::DeviceBuffer& hi, size_t n) const {
  if (!onHost_) return VS_SUBMIT(clamp(r, y, lo, hi, n));
  const float *l = in(lo), *h = in(hi);
  float* yv = out(y);
  for (size_t i = 0; i < n; ++i) yv[i] = std::min(std::max(yv[i], l[i]), h[i]);  // GLSL clamp
}
void DeviceVectors::freeVariables(const vk::DeviceBuffer& x, const vk::DeviceBuffer& g, vk::DeviceBuffer& isFree,
                                  const vk::DeviceBuffer& lower, const vk::DeviceBuffer& upper, size_t n) const {
  if (!onHost_) return VS_SUBMIT(freeVariables(r, x, g, isFree, lower, upper, n));
  const float *xv = in(x), *gv = in(g), *l = in(lower), *h = in(upper);
  float* f = out(isFree);
  for (size_t i = 0; i < n; ++i) {
    const bool heldBelow = xv[i] <= l[i] && gv[i] > 0.0f, heldAbove = xv[i] >= h[i] && gv[i] < 0.0f;
    f[i] = (heldBelow || heldAbove) ? 0.0f : 1.0f;
  }
}
void DeviceVectors::interiorVariables(const vk::DeviceBuffer& x, vk::DeviceBuffer& isInterior,
                                      const vk::DeviceBuffer& lower, const vk::DeviceBuffer& upper, size_t n) const {
  if (!onHost_) return VS_SUBMIT(interiorVariables(r, x, isInterior, lower, upper, n));
  const float *xv = in(x), *l = in(lower), *h = in(upper);
  float* y = out(isInterior);
  for (size_t i = 0; i < n; ++i) y[i] = (xv[i] > l[i] && xv[i] < h[i]) ? 1.0f : 0.0f;
}
#undef VS_SUBMIT

double DeviceVectors::reduce(uint32_t op, const vk::DeviceBuffer& a, const vk::DeviceBuffer& b,
                             const vk::DeviceBuffer* lower, const vk::DeviceBuffer* upper, size_t n) const {
  if (onHost_) {
    const float *av = in(a), *bv = in(b);
    if (op == VS_RED_DOT) {
      double s = 0.0;
      for (size_t i = 0; i < n; ++i) s += double(av[i]) * bv[i];
      return s;
    }
    // Same rule as vector_dot.comp's VS_RED_MAXSTEP, in float like the kernel.
    const float *l = in(*lower), *h = in(*upper);
    float m = 3.0e38f;
    for (size_t i = 0; i < n; ++i) {
      const float d = bv[i];
      float lim = 3.0e38f;
      if (d > 0.0f) lim = (h[i] - av[i]) / d;
      else if (d < 0.0f) lim = (l[i] - av[i]) / d;
      m = std::min(m, std::max(lim, 0.0f));
    }
    return m >= 3.0e38f ? std::numeric_limits<double>::infinity() : double(m);
  }
  size_t groups = (n + kPerGroup - 1) / kPerGroup;
  if (groups == 0) return op == VS_RED_DOT ? 0.0 : std::numeric_limits<double>::infinity();
  uint32_t gx = uint32_t(std::min<size_t>(groups, 65535));
  uint32_t gy = uint32_t((groups + gx - 1) / gx);
  // Groups past `groups` in the last row see an empty range and write a neutral value;
  // the partials buffer is sized for gx * gy groups.
  if (partials_.size() < size_t(gx) * gy * sizeof(float))
    partials_ = vk::DeviceBuffer(ctx_, size_t(gx) * gy * sizeof(float), "reduction partials");
  gpu::ReducePush p{a.address(), b.address(), lower ? lower->address() : 0, upper ? upper->address() : 0,
                    partials_.address(), uint32_t(n), op};
  ctx_.submitAndWait([&](const ::vk::raii::CommandBuffer& cmd) {
    vk::Recorder r(cmd);
    r.dispatch(reduce_, p, gx, gy, 1);
    r.finish();
  });
  auto part = partials_.view<float>();
  if (op == VS_RED_DOT) {
    double s = 0.0;
    for (size_t g = 0; g < groups; ++g) s += part[g];
    return s;
  }
  double m = std::numeric_limits<double>::infinity();
  for (size_t g = 0; g < groups; ++g) m = std::min(m, double(part[g]));
  return m >= 3.0e38 ? std::numeric_limits<double>::infinity() : m;
}

double DeviceVectors::dot(const vk::DeviceBuffer& a, const vk::DeviceBuffer& b, size_t n) const {
  return reduce(VS_RED_DOT, a, b, nullptr, nullptr, n);
}

void DeviceVectors::dots(std::span<const DotPair> pairs, std::span<double> results) const {
  if (onHost_) {
    for (size_t k = 0; k < pairs.size(); ++k) results[k] = reduce(VS_RED_DOT, *pairs[k].a, *pairs[k].b, nullptr, nullptr, pairs[k].n);
    return;
  }
  // Each pair reduces into its own range of the partials buffer.
  std::vector<size_t> first(pairs.size() + 1, 0);
  std::vector<std::pair<uint32_t, uint32_t>> grid(pairs.size());
  for (size_t k = 0; k < pairs.size(); ++k) {
    size_t groups = std::max<size_t>(1, (pairs[k].n + kPerGroup - 1) / kPerGroup);
    uint32_t gx = uint32_t(std::min<size_t>(groups, 65535));
    uint32_t gy = uint32_t((groups + gx - 1) / gx);
    grid[k] = {gx, gy};
    first[k + 1] = first[k] + size_t(gx) * gy;
  }
  if (partials_.size() < first.back() * sizeof(float))
    partials_ = vk::DeviceBuffer(ctx_, first.back() * sizeof(float), "reduction partials");
  ctx_.submitAndWait([&](const ::vk::raii::CommandBuffer& cmd) {
    vk::Recorder r(cmd);
    for (size_t k = 0; k < pairs.size(); ++k) {
      gpu::ReducePush p{pairs[k].a->address(), pairs[k].b->address(), 0, 0, partials_.address() + first[k] * sizeof(float),
                        uint32_t(pairs[k].n), VS_RED_DOT};
      r.dispatch(reduce_, p, grid[k].first, grid[k].second, 1);
    }
    r.finish();
  });
  auto part = partials_.view<float>();
  for (size_t k = 0; k < pairs.size(); ++k) {
    double s = 0.0;
    for (size_t g = first[k]; g < first[k + 1]; ++g) s += part[g];
    results[k] = s;
  }
}

double DeviceVectors::maxStep(const vk::DeviceBuffer& x, const vk::DeviceBuffer& d, const vk::DeviceBuffer& lower,
                              const vk::DeviceBuffer& upper, size_t n) const {
  return reduce(VS_RED_MAXSTEP, x, d, &lower, &upper, n);
}

}  // namespace volstyle
