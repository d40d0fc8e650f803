#include "operators/adjoint_gather.hpp"

#include "linalg/device_vectors.hpp"
#include "operators/texel_views.hpp"

#include <glm/glm.hpp>

#include <limits>
#include <stdexcept>

namespace volstyle {

bool AdjointGather::applies(const MarchSettings& s, bool refracts, int mode) {
  return s.gatherAdjoint && !s.naive && s.traversal == Traversal::March && !refracts &&
         (mode == VS_MODE_EMISSION || mode == VS_MODE_ALBEDO || mode == VS_MODE_JOINT);
}

AdjointGather::AdjointGather(DeviceScene& scene, const MarchSettings& settings, std::vector<gpu::MarchParams> views,
                             std::vector<glm::dmat4> cameraFromGrid, TexelViews& texels)
    : scene_(scene), settings_(settings), views_(std::move(views)), texels_(&texels) {
  if (cameraFromGrid.size() != views_.size()) throw std::logic_error("AdjointGather: one camera matrix per view");
  std::vector<gpu::vec4> rows;
  for (const glm::dmat4& m : cameraFromGrid)
    for (int r = 0; r < 3; ++r) rows.push_back({float(m[0][r]), float(m[1][r]), float(m[2][r]), float(m[3][r])});
  cameras_ = vk::DeviceBuffer(scene.context(), std::max<size_t>(rows.size(), 1) * sizeof(gpu::vec4), "gather cameras");
  if (!rows.empty()) cameras_.upload(rows.data(), rows.size() * sizeof(gpu::vec4));
  for (const gpu::MarchParams& p : views_) pixelCount_ += size_t(p.width) * p.height;
}

AdjointGather::~AdjointGather() = default;

std::vector<gpu::ivec4> AdjointGather::cells(const SparseGrid& grid, const std::vector<uint32_t>& occ, Basis basis) {
  const glm::ivec3 d = grid.dims();
  std::vector<gpu::ivec4> out;
  if (basis == Basis::Box) {  // a box cell is its voxel
    for (const glm::ivec4& o : grid.brickCoords())
      for (int z = 0; z < VS_BRICK_SIZE; ++z)
        for (int y = 0; y < VS_BRICK_SIZE; ++y)
          for (int x = 0; x < VS_BRICK_SIZE; ++x) out.push_back({o.x + x, o.y + y, o.z + z, 0});
    return out;
  }
  // Trilinear cell c (lower corner, -1 .. d-1 per axis) has corners c .. c+1:
  // it is needed when one of them is stored, i.e. for c in [o - 1, o + 7] of a
  // stored brick at o. Marked at c + 1.
  const glm::ivec3 n = d + 1;
  std::vector<uint8_t> mark(size_t(n.x) * n.y * n.z, 0);
  auto at = [&](int x, int y, int z) -> uint8_t& { return mark[size_t(x + 1) + size_t(n.x) * (size_t(y + 1) + size_t(n.y) * (z + 1))]; };
  for (const glm::ivec4& o : grid.brickCoords())
    for (int z = o.z - 1; z < o.z + VS_BRICK_SIZE; ++z)
      for (int y = o.y - 1; y < o.y + VS_BRICK_SIZE; ++y)
        for (int x = o.x - 1; x < o.x + VS_BRICK_SIZE; ++x) at(x, y, z) = 1;
  // The march skips the samples of 4^3 blocks without extinction (their weights
  // are 0 either way); cells outside the block grid (a coordinate -1) it never skips.
  const glm::ivec3 od = d / VS_OCC_SIZE;
  for (int z = -1; z < d.z; ++z)
    for (int y = -1; y < d.y; ++y)
      for (int x = -1; x < d.x; ++x) {
        if (!at(x, y, z)) continue;
        if (x >= 0 && y >= 0 && z >= 0) {
          const glm::ivec3 b = glm::ivec3(x, y, z) >> VS_OCC_SHIFT;
          if (!(occ[size_t(b.x) + size_t(od.x) * (size_t(b.y) + size_t(od.y) * b.z)] & VS_OCC_EXTINCTION)) continue;
        }
        out.push_back({x, y, z, 0});
      }
  return out;
}

const vk::Kernel& AdjointGather::weightsKernel() {
  if (!weightsKernel_) {
    // The forward march's constants, emission mode: the weights T_j alpha_j do
    // not depend on the mode (sigma_t is the same stored value through either of
    // its copies). No refraction: the gather is built only for straight rays.
    const std::vector<int32_t> spec = marchSpecConstants(settings_, VS_MODE_EMISSION, false, false);
    weightsKernel_ = std::make_unique<vk::Kernel>(scene_.context(),
                                                  texels_ ? "ray_march_sample_weights_texels" : "ray_march_sample_weights",
                                                  spec, sizeof(gpu::SampleWeightsPush), texels_ ? VS_TEXEL_BINDINGS : 0);
  }
  return *weightsKernel_;
}

const vk::Kernel& AdjointGather::gatherKernel(int mode) const {
  auto& k = gatherKernels_[mode];
  if (!k) {
    k = std::make_unique<vk::Kernel>(scene_.context(), "adjoint_gather", marchSpecConstants(settings_, mode, false, false),
                                     sizeof(gpu::GatherPush), VS_GATHER_BINDINGS);
  }
  return *k;
}

bool AdjointGather::prepare() {
  if (builtFor_ == scene_.extinctionVersion()) return usable_;
  const vk::Context& ctx = scene_.context();
  if (!params_.valid()) {
    params_ = vk::DeviceBuffer(ctx, views_.size() * sizeof(gpu::MarchParams), "sample-weight march params");
    params_.upload(views_.data(), views_.size() * sizeof(gpu::MarchParams));
    rays_ = vk::DeviceBuffer(ctx, std::max<size_t>(pixelCount_, 1) * 4 * sizeof(uint32_t), "camera rays' samples");
  }
  const vk::Kernel& k = weightsKernel();
  const std::vector<::vk::BufferView> views = texels_ ? texels_->forDispatch(nullptr) : std::vector<::vk::BufferView>{};
  auto recordPass = [&](bool countOnly) {
    ctx.submitAndWait([&](const ::vk::raii::CommandBuffer& cmd) {
      vk::Recorder r(cmd);
      for (size_t v = 0; v < views_.size(); ++v) {
        gpu::SampleWeightsPush push{};
        push.params = params_.address() + v * sizeof(gpu::MarchParams);
        push.rays = rays_.address();
        push.weights = countOnly ? 0 : weights_.address();
        push.countOnly = countOnly ? 1u : 0u;
        r.dispatch(k, push, views, (views_[v].width + 7) / 8, (views_[v].height + 7) / 8, 1);
      }
      r.finish();
    });
  };

  // Pass 1: t0, dt and the sample count per ray; the counts' prefix sum places
  // each ray's weights.
  recordPass(true);
  std::vector<uint32_t> rays(pixelCount_ * 4);
  rays_.download(rays.data(), rays.size() * sizeof(uint32_t));
  uint64_t total = 0;
  for (size_t k = 0; k < pixelCount_; ++k) {
    rays[k * 4 + VS_RAY_FIRST] = uint32_t(total);
    total += rays[k * 4 + VS_RAY_SAMPLES];
  }
  builtFor_ = scene_.extinctionVersion();
  // 32-bit offsets, and every weight within one texel view.
  usable_ = total <= std::min<uint64_t>(std::numeric_limits<int32_t>::max(), ctx.maxTexelBufferElements());
  if (!usable_) return false;
  rays_.upload(rays.data(), rays.size() * sizeof(uint32_t));
  sampleCount_ = size_t(total);
  const size_t weightBytes = std::max<size_t>(sampleCount_, 1) * sizeof(float);
  if (!weights_.valid() || weights_.size() < weightBytes) weights_ = vk::DeviceBuffer(ctx, weightBytes, "sample weights");
  weights_.fillZero();  // samples the march skips or never reaches keep weight 0

  // Pass 2: the weights.
  recordPass(false);

  const std::vector<gpu::ivec4> c = cells(scene_.grid(), scene_.occupancyHost(), settings_.basis);
  cellCount_ = c.size();
  const size_t cellBytes = std::max<size_t>(cellCount_, 1) * sizeof(gpu::ivec4);
  if (!cells_.valid() || cells_.size() < cellBytes) cells_ = vk::DeviceBuffer(ctx, cellBytes, "gather cells");
  if (cellCount_ > 0) cells_.upload(c.data(), cellBytes);
  return true;
}

const vk::Kernel& AdjointGather::storedWeightsKernel(int mode) {
  auto& k = storedWeightsKernels_[mode];
  if (!k) {
    // fp32 unknowns only (RayOperator::applyWSparse keeps fp16 unknowns on applyW).
    k = std::make_unique<vk::Kernel>(scene_.context(), "ray_march_stored_weights_texels",
                                     marchSpecConstants(settings_, mode, false, false),
                                     sizeof(gpu::SampleWeightsPush), VS_GATHER_BINDINGS);
  }
  return *k;
}

void AdjointGather::recordSparseW(vk::Recorder& r, const DeviceVectors& vectors, int mode,
                                  const vk::DeviceBuffer& params, const vk::DeviceBuffer& x, int blocks,
                                  const std::vector<size_t>& inscatterFields) {
  if (!current()) throw std::logic_error("AdjointGather::recordSparseW before prepare() for the current extinction");
  const size_t occupancyWords = scene_.occupancy.size() / sizeof(uint32_t);
  if (!sparseOccupancy_.valid())
    sparseOccupancy_ = vk::DeviceBuffer(scene_.context(), scene_.occupancy.size(), "occupancy of a correction");
  if (!correctionBlocksKernel_)
    correctionBlocksKernel_ =
        std::make_unique<vk::Kernel>(scene_.context(), "correction_blocks", std::vector<int32_t>{},
                                     sizeof(gpu::CorrectionBlocksPush));
  vectors.fill(r, sparseOccupancy_, occupancyWords, 0.0f);  // the bits of 0.0f are 0
  const SparseGrid& g = scene_.grid();
  gpu::CorrectionBlocksPush cb{};
  cb.x = x.address();
  cb.brickCoords = scene_.brickCoords.address();
  cb.occupancy = scene_.occupancy.address();
  cb.mask = sparseOccupancy_.address();
  cb.gridDims = {g.dims().x, g.dims().y, g.dims().z, 0};
  cb.slotCount = uint32_t(g.slotCount());
  cb.blocks = uint32_t(blocks);
  r.dispatch1D(*correctionBlocksKernel_, cb, g.slotCount(), 64);

  using F = ::vk::Format;
  const vk::Kernel& k = storedWeightsKernel(mode);
  for (size_t v = 0; v < views_.size(); ++v) {
    std::vector<::vk::BufferView> views = texels_->forDispatch(&x, inscatterFields.at(v));
    views[VS_TEXEL_OCCUPANCY] = sparseOccupancy_.texelView(F::eR32Uint, 0, 4);
    views.resize(VS_GATHER_BINDINGS);
    views[VS_GATHER_RAYS] = rays_.texelView(F::eR32G32B32A32Uint, 0, 16);
    views[VS_GATHER_WEIGHTS] = weights_.texelView(F::eR32Sfloat, 0, 4);
    views[VS_GATHER_PIXELS] = views[VS_GATHER_WEIGHTS];  // not read by this variant
    gpu::SampleWeightsPush push{};
    push.params = params.address() + v * sizeof(gpu::MarchParams);
    push.rays = rays_.address();
    push.weights = weights_.address();
    r.dispatch(k, push, views, (views_[v].width + 7) / 8, (views_[v].height + 7) / 8, 1);
  }
}

void AdjointGather::record(vk::Recorder& r, int mode, const vk::DeviceBuffer& params, const vk::DeviceBuffer& y,
                           bool perViewInscatter) const {
  if (!current()) throw std::logic_error("AdjointGather::record before prepare() for the current extinction");
  if (cellCount_ == 0) return;
  const vk::Kernel& k = gatherKernel(mode);
  using F = ::vk::Format;
  std::vector<::vk::BufferView> views = texels_->forDispatch(nullptr);
  views.resize(VS_GATHER_BINDINGS);
  views[VS_GATHER_PIXELS] = y.texelView(F::eR32G32B32A32Sfloat, 0, 16);
  views[VS_GATHER_RAYS] = rays_.texelView(F::eR32G32B32A32Uint, 0, 16);
  views[VS_GATHER_WEIGHTS] = weights_.texelView(F::eR32Sfloat, 0, 4);
  // One dispatch for all views: each cell sums every view's samples before its
  // atomics, and loads its corners once.
  gpu::GatherPush push{};
  push.params = params.address();
  push.cameras = cameras_.address();
  push.cells = cells_.address();
  push.cellCount = uint32_t(cellCount_);
  push.viewCount = uint32_t(views_.size());
  push.perViewInscatter = perViewInscatter ? 1u : 0u;
  r.dispatch1D(k, push, cellCount_, 64, views);
}

}  // namespace volstyle
