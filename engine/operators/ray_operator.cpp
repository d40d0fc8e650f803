#include "operators/ray_operator.hpp"

#include <algorithm>

#include "linalg/device_vectors.hpp"
#include "operators/adjoint_gather.hpp"
#include "operators/refraction_setup.hpp"
#include "operators/texel_views.hpp"

#include <cmath>
#include <stdexcept>

namespace volstyle {

namespace {
gpu::vec4 row(const glm::dmat4& m, int r) { return {float(m[0][r]), float(m[1][r]), float(m[2][r]), float(m[3][r])}; }
gpu::vec4 row3(const glm::dmat3& m, int r) { return {float(m[0][r]), float(m[1][r]), float(m[2][r]), 0.0f}; }
}  // namespace

RayOperator::RayOperator(DeviceScene& scene, std::vector<Camera> views, MarchSettings settings)
    : scene_(scene), views_(std::move(views)), settings_(settings),
      vectors_(std::make_unique<DeviceVectors>(scene.context())) {
  // The fields are stored as the scene says; settings that say otherwise would make
  // the CPU twin (which reads settings.storage) model another operator.
  StoragePrecision fields = settings_.storage;
  fields.unknown = scene_.storage().unknown;
  if (!(fields == scene_.storage()))
    throw std::logic_error("RayOperator: settings.storage (" + describe(settings_.storage) +
                           ") disagrees with the scene's field storage (" + describe(scene_.storage()) + ")");
  if (settings_.storage.unknown == Precision::Fp16) packer_ = std::make_unique<HalfPacker>(scene_.context());
  const SparseGrid& g = scene_.grid();
  const EnvironmentMap& env = scene_.environment();
  if (scene_.hasRefraction()) {
    // The field itself is on the device already; the geometry is the grid's.
    gpu::RefractionParams rp = refractionParams(refractionGeometry(g, settings_, nullptr), env, scene_.refractiveIndex.address());
    refractionParams_ = vk::DeviceBuffer(scene_.context(), sizeof(rp), "refraction params");
    refractionParams_.upload(&rp, sizeof(rp));
  }
  if (settings_.texelLoads && !settings_.naive) texels_ = scene_.texelViews();  // null where not offered
  std::vector<glm::dmat4> cameraFromGrid;  // per view, for the adjoint gather's pixel footprints
  for (const auto& cam : views_) {
    pixelOffset_.push_back(pixelCount_);
    gpu::MarchParams p{};
    p.brickTable = scene_.brickTable.address();
    p.occupancy = scene_.occupancy.address();
    p.refraction = scene_.hasRefraction() ? refractionParams_.address() : 0;
    p.sigmaT = scene_.sigmaT.address();
    p.lscat = scene_.lscat.address();
    p.sigmaLscat = scene_.sigmaLscat.valid() ? scene_.sigmaLscat.address() : 0;  // fp32 sigma_t and Lscat only
    p.emission = scene_.emission.address();
    p.albedo = scene_.albedo.address();
    p.envMap = scene_.envMap.address();
    glm::dmat4 gridFromCamera = g.gridFromWorld() * cam.worldFromCamera;
    glm::dmat3 envFromCamera = env.mapFromWorld() * glm::dmat3(cam.worldFromCamera);
    for (int r = 0; r < 3; ++r) {
      p.indexFromCamera[r] = row(gridFromCamera, r);
      p.envFromCamera[r] = row3(envFromCamera, r);
    }
    glm::vec3 c = env.constantRadiance();
    p.constantBackground = {c.r, c.g, c.b, 0.0f};
    p.gridDims = {g.dims().x, g.dims().y, g.dims().z, 0};
    p.brickDims = {g.brickDims().x, g.brickDims().y, g.brickDims().z, 0};
    p.width = uint32_t(cam.width);
    p.height = uint32_t(cam.height);
    p.pixelOffset = uint32_t(pixelCount_);
    p.slotCount = uint32_t(g.slotCount());
    p.tanHalfFovY = float(std::tan(glm::radians(cam.fovYDegrees) * 0.5));
    p.aspect = float(cam.width) / float(cam.height);
    p.stepIndex = float(settings_.stepIndex());
    p.envWidth = uint32_t(env.width());
    p.envHeight = uint32_t(env.height());
    p.minTransmittance = float(settings_.minTransmittance);
    baseParams_.push_back(p);
    cameraFromGrid.push_back(glm::inverse(gridFromCamera));
    pixelCount_ += cam.pixelCount();
  }
  if (texels_ && AdjointGather::applies(settings_, scene_.hasRefraction(), VS_MODE_EMISSION))
    gather_ = std::make_unique<AdjointGather>(scene_, settings_, baseParams_, std::move(cameraFromGrid), *texels_);
}

std::vector<size_t> RayOperator::inscatterFields() const {
  std::vector<size_t> f;
  for (const Camera& c : views_) f.push_back(scene_.inscatterFieldOf(c));
  return f;
}

bool RayOperator::gathersAdjoint(Linearisation l) const {
  return gather_ && AdjointGather::applies(settings_, scene_.hasRefraction(), int(l)) && !gather_->refused();
}

void RayOperator::prepareAdjoint() {
  if (gather_) gather_->prepare();
}

RayOperator::~RayOperator() = default;

const vk::Kernel& RayOperator::kernel(bool adjoint, int mode) {
  auto& k = kernels_[{adjoint, mode}];
  if (!k) {
    const std::vector<int32_t> spec = marchSpecConstants(settings_, mode, /*readsHalfUnknown=*/!adjoint, scene_.hasRefraction());
    std::string name = adjoint ? "ray_march_adjoint" : "ray_march_forward";
    if (texels_) name += "_texels";  // texel_views.hpp
    k = std::make_unique<vk::Kernel>(scene_.context(), name, spec, sizeof(gpu::MarchPush),
                                     texels_ ? VS_TEXEL_BINDINGS : 0);
  }
  return *k;
}

vk::DeviceBuffer& RayOperator::params(Pass pass, int mode, uint64_t unknownAddr, uint64_t pixelAddr) {
  auto& buf = paramBuffers_[pass];
  if (!buf.valid()) buf = vk::DeviceBuffer(scene_.context(), baseParams_.size() * sizeof(gpu::MarchParams), "march params");
  auto p = buf.view<gpu::MarchParams>();
  for (size_t v = 0; v < baseParams_.size(); ++v) {
    p[v] = baseParams_[v];
    p[v].unknown = unknownAddr;
    p[v].pixels = pixelAddr;
    // The view's in-scatter field, looked up now: computeInscatter may have
    // reallocated the fields since this operator was built.
    const size_t field = scene_.inscatterFieldOf(views_[v]);
    p[v].lscat = scene_.lscatAddress(field);
    p[v].sigmaLscat = scene_.sigmaLscatAddress(field);
  }
  return buf;
}

void RayOperator::recordMarch(vk::Recorder& r, Pass pass, int mode, uint64_t unknownAddr, uint64_t pixelAddr,
                              size_t first, size_t count, const vk::DeviceBuffer* unknown) {
  vk::DeviceBuffer& buf = params(pass, mode, unknownAddr, pixelAddr);
  const vk::Kernel& k = kernel(pass == Pass::Adjoint, mode);
  const size_t end = first + std::min(count, views_.size() - std::min(first, views_.size()));
  for (size_t v = first; v < end; ++v) {
    const std::vector<::vk::BufferView> views =
        texels_ ? texels_->forDispatch(unknown, scene_.inscatterFieldOf(views_[v])) : std::vector<::vk::BufferView>{};
    gpu::MarchPush push{buf.address() + v * sizeof(gpu::MarchParams)};
    r.dispatch(k, push, views, (views_[v].width + 7) / 8, (views_[v].height + 7) / 8, 1);
  }
}

void RayOperator::recordRender(vk::Recorder& r, vk::DeviceBuffer& pixels) {
  recordMarch(r, Pass::Render, VS_MODE_RENDER, 0, pixels.address());
}

void RayOperator::recordW(vk::Recorder& r, Linearisation l, const vk::DeviceBuffer& x, vk::DeviceBuffer& y) {
  if (!packer_) {
    recordMarch(r, Pass::Forward, int(l), x.address(), y.address(), 0, SIZE_MAX, &x);
    return;
  }
  // Sized once for the largest unknown space (Joint), so a batch that records W for
  // several linearisations never frees a buffer an earlier dispatch still reads.
  const size_t n = unknownSize(l);
  if (!packedUnknown_.valid())
    packedUnknown_ = vk::DeviceBuffer(scene_.context(), HalfPacker::packedBytes(unknownSize(Linearisation::Joint)),
                                      "unknowns (fp16)");
  packer_->record(r, x, packedUnknown_, n);
  recordMarch(r, Pass::Forward, int(l), packedUnknown_.address(), y.address());
}

void RayOperator::recordWt(vk::Recorder& r, Linearisation l, const vk::DeviceBuffer& y, vk::DeviceBuffer& x) {
  vectors_->fill(r, x, unknownSize(l), 0.0f);
  if (gathersAdjoint(l) && gather_->current()) {
    gather_->record(r, int(l), params(Pass::Adjoint, int(l), x.address(), y.address()), y, scene_.viewDependent());
    return;
  }
  recordMarch(r, Pass::Adjoint, int(l), x.address(), y.address());
}

void RayOperator::render(vk::DeviceBuffer& pixels) {
  scene_.context().submitAndWait([&](const ::vk::raii::CommandBuffer& cmd) {
    vk::Recorder r(cmd);
    recordRender(r, pixels);
    r.finish();
  });
}

void RayOperator::renderView(size_t view, vk::DeviceBuffer& pixels) {
  scene_.context().submitAndWait([&](const ::vk::raii::CommandBuffer& cmd) {
    vk::Recorder r(cmd);
    recordMarch(r, Pass::Render, VS_MODE_RENDER, 0, pixels.address(), view, 1);
    r.finish();
  });
}

void RayOperator::applyW(Linearisation l, const vk::DeviceBuffer& x, vk::DeviceBuffer& y) {
  scene_.context().submitAndWait([&](const ::vk::raii::CommandBuffer& cmd) {
    vk::Recorder r(cmd);
    recordW(r, l, x, y);
    r.finish();
  });
}

// fp16 unknowns: W reads a packed copy, which the stored-weights march does not.
bool RayOperator::sparseWPays(Linearisation l) const { return !packer_ && gathersAdjoint(l); }

void RayOperator::applyWSparse(Linearisation l, const vk::DeviceBuffer& x, vk::DeviceBuffer& y) {
  if (!sparseWPays(l) || !gather_->prepare()) {
    applyW(l, x, y);
    return;
  }
  scene_.context().submitAndWait([&](const ::vk::raii::CommandBuffer& cmd) {
    vk::Recorder r(cmd);
    gather_->recordSparseW(r, *vectors_, int(l), params(Pass::Forward, int(l), x.address(), y.address()), x,
                           unknownBlocks(l), inscatterFields());
    r.finish();
  });
}

void RayOperator::applyWt(Linearisation l, const vk::DeviceBuffer& y, vk::DeviceBuffer& x) {
  if (gathersAdjoint(l)) gather_->prepare();  // a no-op while the extinction is unchanged
  scene_.context().submitAndWait([&](const ::vk::raii::CommandBuffer& cmd) {
    vk::Recorder r(cmd);
    recordWt(r, l, y, x);
    r.finish();
  });
}

}  // namespace volstyle
