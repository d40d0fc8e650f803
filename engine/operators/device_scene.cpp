#include "operators/device_scene.hpp"

#include "operators/texel_views.hpp"
#include "scene/phase.hpp"

#include <volstyle/gpu_layout.h>

#include <fmt/format.h>

#include <algorithm>
#include <stdexcept>

namespace volstyle {

static_assert(DeviceScene::kViewersPerPass == VS_INSCATTER_VIEWS);

namespace {
template <class T>
vk::DeviceBuffer makeBuffer(const vk::Context& ctx, const std::vector<T>& data, const char* label) {
  vk::DeviceBuffer b(ctx, data.size() * sizeof(T), label);
  if (!data.empty()) b.upload(data.data(), data.size() * sizeof(T));
  return b;
}

// A field as its storage precision says: floats, or halves packed two per word
// (rounded on the host with the same integer steps the device uses).
vk::DeviceBuffer makeField(const vk::Context& ctx, Precision p, const std::vector<float>& values, const char* label) {
  if (p == Precision::Fp32) return makeBuffer(ctx, values, label);
  return makeBuffer(ctx, packHalves(values), label);
}
}  // namespace

DeviceScene::DeviceScene(const vk::Context& ctx, const Medium& medium, const EnvironmentMap& env,
                         StoragePrecision storage)
    : storage_(storage), ctx_(ctx), grid_(medium.grid), env_(env) {
  if (storage_.lscat == Precision::Fp16) packer_ = std::make_unique<HalfPacker>(ctx);
  if (grid_.slotCount() >= (size_t(1) << 32) / 6)
    throw std::runtime_error(fmt::format("volume has {} voxel slots; at most {} are addressable", grid_.slotCount(),
                                         (size_t(1) << 32) / 6));
  brickTable = makeBuffer(ctx, grid_.brickTable(), "brick table");
  brickCoords = makeBuffer(ctx, grid_.brickCoords(), "brick coordinates");
  sigmaT = makeField(ctx, storage_.sigmaT, medium.sigmaT.values, "sigma_t");
  emission = makeField(ctx, storage_.emission, medium.emission.values, "emission");
  albedo = makeField(ctx, storage_.albedo, medium.albedo.values, "albedo");
  anisotropy_ = medium.anisotropy;
  if (!validAnisotropy(anisotropy_))
    throw std::invalid_argument(fmt::format("medium anisotropy {} is outside (-1, 1)", anisotropy_));
  if (!medium.anisotropyField.values.empty()) {
    if (medium.anisotropyField.values.size() != grid_.slotCount())
      throw std::invalid_argument("medium anisotropy field: one value per voxel slot");
    for (float g : medium.anisotropyField.values)
      if (!validAnisotropy(g)) throw std::invalid_argument(fmt::format("medium anisotropy {} is outside (-1, 1)", g));
    anisotropyField_ = makeBuffer(ctx, medium.anisotropyField.values, "anisotropy");
    anisotropyHost_ = medium.anisotropyField.values;
  }
  allocateInscatter(1);
  std::vector<gpu::vec4> texels;
  for (const auto& p : env_.pixels()) texels.push_back({p.r, p.g, p.b, 0.0f});
  envMap = makeBuffer(ctx, texels, "environment map");
  updateOccupancy(medium.sigmaT.values);
  if (!medium.refractiveIndex.empty()) refractiveIndex = makeBuffer(ctx, medium.refractiveIndex.values, "refractive index");
  sigmaHost_ = medium.sigmaT.values;
  packSigmaLscat(std::vector<float>(grid_.slotCount() * 3, 0.0f));
}

DeviceScene::~DeviceScene() = default;

void DeviceScene::allocateInscatter(size_t fields) {
  const size_t lscatCount = grid_.slotCount() * 3 * fields;
  const size_t bytes = storage_.lscat == Precision::Fp16 ? HalfPacker::packedBytes(lscatCount) : lscatCount * sizeof(float);
  if (lscat.valid() && lscat.size() == bytes) return;
  lscat = vk::DeviceBuffer(ctx_, bytes, "in-scatter");
  lscat.fillZero();
  sigmaLscat = vk::DeviceBuffer();  // repacked for the new count by packSigmaLscat
}

size_t DeviceScene::findViewer(const Camera& cam) const {
  const glm::dvec3 pos(cam.worldFromCamera[3]);
  for (size_t f = 0; f < viewerPositions_.size(); ++f)
    if (glm::length(viewerPositions_[f] - pos) <= 1e-9 * std::max(1.0, glm::length(pos))) return f;
  return SIZE_MAX;
}

size_t DeviceScene::inscatterFieldOf(const Camera& cam) const {
  if (viewerPositions_.empty()) return 0;  // isotropic, or not computed yet (zeros, as an isotropic scene's)
  const size_t f = findViewer(cam);
  if (f == SIZE_MAX) throw std::logic_error("DeviceScene: no in-scatter field was computed for a camera at this position");
  return f;
}

bool DeviceScene::hasInscatterFor(const std::vector<Camera>& cameras) const {
  if (!viewDependent()) return true;
  for (const Camera& c : cameras)
    if (findViewer(c) == SIZE_MAX) return false;
  return true;
}

void DeviceScene::ensureInscatterFor(const std::vector<Camera>& cameras) {
  if (!hasInscatterFor(cameras)) computeInscatter(lastLights_, lastSettings_, cameras);
}

uint64_t DeviceScene::lscatAddress(size_t field) const {
  const size_t floats = grid_.slotCount() * 3 * field;  // even: slot counts are multiples of 512
  return lscat.address() + (storage_.lscat == Precision::Fp16 ? floats * 2 : floats * sizeof(float));
}

uint64_t DeviceScene::sigmaLscatAddress(size_t field) const {
  return sigmaLscat.valid() ? sigmaLscat.address() + grid_.slotCount() * sizeof(gpu::vec4) * field : 0;
}

TexelViews* DeviceScene::texelViews() {
  if (!texelViewsChecked_) {
    texelViewsChecked_ = true;
    if (TexelViews::available(*this)) texelViews_ = std::make_unique<TexelViews>(*this);
  }
  return texelViews_.get();
}

void DeviceScene::packSigmaLscat(const std::vector<float>& ls) {
  // The 64-bit load path reads fp32 fields only; fp16 storage has its own packing.
  if (storage_.sigmaT == Precision::Fp16 || storage_.lscat == Precision::Fp16) return;
  const size_t slots = grid_.slotCount();
  std::vector<gpu::vec4> packed(ls.size() / 3);
  for (size_t s = 0; s < packed.size(); ++s) packed[s] = {sigmaHost_[s % slots], ls[s * 3], ls[s * 3 + 1], ls[s * 3 + 2]};
  if (!sigmaLscat.valid() || sigmaLscat.size() != packed.size() * sizeof(gpu::vec4))
    sigmaLscat = makeBuffer(ctx_, packed, "packed sigma_t + in-scatter");
  else sigmaLscat.upload(packed.data(), packed.size() * sizeof(gpu::vec4));
}

std::vector<uint32_t> DeviceScene::occupancyGrid(const SparseGrid& grid, const std::vector<float>& sigmaT) {
  const glm::ivec3 od = grid.dims() / VS_OCC_SIZE;  // dims are multiples of 8
  std::vector<uint32_t> occ(size_t(od.x) * od.y * od.z, 0);
  // Voxel v lies in the grown box [4b - 1, 4b + 5) of blocks b = ceil((v - 4) / 4) .. floor((v + 1) / 4).
  auto firstBlock = [](int v) { return std::max(0, (v - 4 + 3 + 4) / 4 - 1); };  // ceil((v-4)/4), v >= 0
  auto lastBlock = [](int v, int n) { return std::min(n - 1, (v + 1) / 4); };
  for (uint32_t s = 0; s < grid.slotCount(); ++s) {
    const uint32_t bits = VS_OCC_STORED | (sigmaT[s] != 0.0f ? VS_OCC_EXTINCTION : 0u);
    const glm::ivec3 v = grid.voxelOfSlot(s);
    for (int z = firstBlock(v.z); z <= lastBlock(v.z, od.z); ++z)
      for (int y = firstBlock(v.y); y <= lastBlock(v.y, od.y); ++y)
        for (int x = firstBlock(v.x); x <= lastBlock(v.x, od.x); ++x)
          occ[size_t(x) + size_t(od.x) * (size_t(y) + size_t(od.y) * z)] |= bits;
  }
  return occ;
}

void DeviceScene::updateOccupancy(const std::vector<float>& sigma) {
  occupancyHost_ = occupancyGrid(grid_, sigma);
  const std::vector<uint32_t>& occ = occupancyHost_;
  size_t clear = 0;
  for (uint32_t o : occ) clear += (o & VS_OCC_EXTINCTION) ? 0 : 1;
  skippableFraction_ = occ.empty() ? 0.0 : double(clear) / double(occ.size());
  if (!occupancy.valid()) occupancy = makeBuffer(ctx_, occ, "occupancy grid");
  else occupancy.upload(occ.data(), occ.size() * sizeof(uint32_t));
}

void DeviceScene::uploadField(vk::DeviceBuffer& buf, Precision p, const std::vector<float>& values) {
  if (p == Precision::Fp32) {
    buf.upload(values.data(), values.size() * sizeof(float));
  } else {
    std::vector<uint32_t> words = packHalves(values);
    buf.upload(words.data(), words.size() * sizeof(uint32_t));
  }
}

void DeviceScene::uploadAlbedo(const VoxelField& rho) { uploadField(albedo, storage_.albedo, rho.values); }
void DeviceScene::uploadEmission(const VoxelField& le) { uploadField(emission, storage_.emission, le.values); }
void DeviceScene::uploadSigmaT(const VoxelField& s) {
  uploadField(sigmaT, storage_.sigmaT, s.values);
  updateOccupancy(s.values);  // the skipping promise depends on where sigma_t is zero
  sigmaHost_ = s.values;
  ++extinctionVersion_;
  beyondSingle_.clear();  // the orders of scattering were those of the old extinction
  beyondMoment_.clear();
  packSigmaLscat(downloadInscatter());
}

std::vector<gpu::LightSample> DeviceScene::lightSamples(const std::vector<LightDirection>& lights) const {
  glm::dmat3 gridFromWorld(grid_.gridFromWorld());
  std::vector<gpu::LightSample> samples;
  for (const auto& l : lights) {
    glm::dvec3 d = gridFromWorld * l.direction;
    samples.push_back({{float(d.x), float(d.y), float(d.z), 1.0f},
                       {float(l.weight.x), float(l.weight.y), float(l.weight.z), 0.0f}});
  }
  return samples;
}

void DeviceScene::runInscatterKernel(const std::vector<gpu::LightSample>& samples, gpu::InscatterParams p, int mode,
                                     const MarchSettings& settings, uint32_t viewerCount, bool accumulate) {
  vk::DeviceBuffer lightBuf = makeBuffer(ctx_, samples.empty() ? std::vector<gpu::LightSample>(1) : samples, "light samples");
  p.brickTable = brickTable.address();
  p.brickCoords = brickCoords.address();
  p.sigmaT = sigmaT.address();
  p.lights = lightBuf.address();
  p.occupancy = occupancy.address();
  glm::ivec3 d = grid_.dims(), b = grid_.brickDims();
  p.gridDims = {d.x, d.y, d.z, 0};
  p.brickDims = {b.x, b.y, b.z, 0};
  p.lightCount = uint32_t(samples.size());
  p.slotCount = uint32_t(grid_.slotCount());
  p.stepIndex = float(settings.shadowStepIndex());
  p.fieldStride = uint32_t(grid_.slotCount() * 3);
  const glm::dmat3 worldFromIndex(grid_.worldFromGrid());
  for (int r = 0; r < 3; ++r)
    p.worldFromIndex[r] = {float(worldFromIndex[0][r]), float(worldFromIndex[1][r]), float(worldFromIndex[2][r]), 0.0f};
  vk::DeviceBuffer paramBuf(ctx_, sizeof(p), "inscatter params");
  paramBuf.upload(&p, sizeof(p));
  // Texel loads of sigma_t, the brick table and occupancy on the fast path, as in
  // RayOperator (texel_views.hpp); the sums are the same.
  TexelViews* texels = settings.texelLoads && !settings.naive ? texelViews() : nullptr;
  // One pipeline per specialisation, kept: building it is a shader compile
  // (on lavapipe an LLVM JIT), and the orders of scattering dispatch the
  // same one order after order.
  const std::vector<int32_t> spec{mode, int32_t(settings.basis), settings.naive ? 0 : 1, int32_t(settings.traversal),
                                  int32_t(storage_.halfMask()), texels ? 1 : 0};
  std::unique_ptr<vk::Kernel>& cached = inscatterKernels_[spec];
  if (!cached)
    cached = std::make_unique<vk::Kernel>(ctx_, texels ? "inscatter_texels" : "inscatter",
                                          std::vector<int32_t>(spec.begin(), spec.end() - 1), sizeof(gpu::InscatterPush),
                                          texels ? VS_TEXEL_BINDINGS : 0);
  const vk::Kernel& kernel = *cached;
  const std::vector<::vk::BufferView> views = texels ? texels->forDispatch(nullptr) : std::vector<::vk::BufferView>{};
  // Chunks of lights per dispatch keep each invocation short (GPU watchdogs; and
  // lavapipe was seen to return too small sums for one dispatch with thousands of
  // lights per thread, while chunked dispatches agree with the CPU twin).
  // Submissions hold at most kPairsPerSubmission (voxel, light) pairs, the
  // light chunk's voxels split into slot ranges: the context's stop flag is
  // checked between them, so a stop lands within one (65 536 light
  // directions on 1 M voxels were one submission of minutes that ignored
  // SIGTERM; tests/hostile/test_entry_paths.cpp prints how soon a run exits
  // after SIGTERM in such an in-scatter). At least one submission per light
  // chunk, more for grids over kPairsPerSubmission / 128 slots.
  constexpr uint32_t kLightsPerDispatch = 128;
  constexpr uint64_t kPairsPerSubmission = uint64_t(1) << 24;
  const uint64_t slots = grid_.slotCount();
  // A view-dependent field is computed VS_INSCATTER_VIEWS viewers at a time: each
  // shadow ray is shared by the viewers of its dispatch.
  for (uint32_t firstView = 0; firstView == 0 || firstView < viewerCount; firstView += VS_INSCATTER_VIEWS) {
    const uint32_t viewCount = std::min<uint32_t>(VS_INSCATTER_VIEWS, viewerCount - std::min(firstView, viewerCount));
    if (samples.empty()) {
      ctx_.submitAndWait([&](const ::vk::raii::CommandBuffer& cmd) {
        vk::Recorder r(cmd);
        gpu::InscatterPush push{paramBuf.address(), 0, 0, 0, 0, firstView, viewCount};
        r.dispatch1D(kernel, push, slots, 64, views);
        r.finish();
      });
    }
    for (uint32_t first = 0; first < samples.size(); first += kLightsPerDispatch) {
      const uint32_t count = std::min<uint32_t>(kLightsPerDispatch, uint32_t(samples.size()) - first);
      const uint64_t slotsPerSubmission = std::max<uint64_t>(64, (kPairsPerSubmission / count) / 64 * 64);
      for (uint64_t slot0 = 0; slot0 < slots;) {
        const uint64_t n = std::min<uint64_t>(slotsPerSubmission, slots - slot0);
        ctx_.submitAndWait([&](const ::vk::raii::CommandBuffer& cmd) {
          vk::Recorder r(cmd);
          gpu::InscatterPush push{paramBuf.address(), first, count, first > 0 || accumulate ? 1u : 0u,
                                  uint32_t(slot0), firstView, viewCount};
          r.dispatch1D(kernel, push, n, 64, views);
          r.finish();
        });
        slot0 += n;
      }
    }
  }
}

void DeviceScene::computeInscatter(const std::vector<LightDirection>& lights, const MarchSettings& settings,
                                   const std::vector<Camera>& viewers, std::vector<float>* moment) {
  if (viewDependent() && viewers.empty())
    throw std::logic_error("DeviceScene::computeInscatter: an anisotropic phase needs the viewers");
  if (viewDependent() && moment)
    throw std::logic_error("DeviceScene::computeInscatter: the first moment is computed for isotropic scenes only");
  lastLights_ = lights;
  lastSettings_ = settings;
  viewerPositions_.clear();
  if (viewDependent())
    for (const Camera& c : viewers) viewerPositions_.emplace_back(c.worldFromCamera[3]);
  const size_t fields = inscatterFieldCount();
  allocateInscatter(fields);
  std::vector<gpu::vec4> viewerIndex;
  for (const glm::dvec3& w : viewerPositions_) {
    glm::dvec3 q(grid_.gridFromWorld() * glm::dvec4(w, 1.0));
    viewerIndex.push_back({float(q.x), float(q.y), float(q.z), 0.0f});
  }
  vk::DeviceBuffer viewerBuf = makeBuffer(ctx_, viewerIndex.empty() ? std::vector<gpu::vec4>(1) : viewerIndex, "viewers");
  gpu::InscatterParams p{};
  // The light sum accumulates in fp32 (chunks add to it); an fp16 in-scatter field
  // is packed from it afterwards and the fp32 buffer let go.
  const bool half = storage_.lscat == Precision::Fp16;
  vk::DeviceBuffer accum;
  if (half) accum = vk::DeviceBuffer(ctx_, grid_.slotCount() * 3 * fields * sizeof(float), "in-scatter accumulation");
  p.lscatOut = half ? accum.address() : lscat.address();
  p.anisotropy = float(anisotropy_);
  if (anisotropyField_.valid()) p.anisotropyField = anisotropyField_.address();
  p.viewers = viewerBuf.address();
  vk::DeviceBuffer momentBuf;
  if (moment) {
    momentBuf = vk::DeviceBuffer(ctx_, grid_.slotCount() * 9 * sizeof(float), "in-scatter first moment");
    momentBuf.fillZero();  // written only where lights are (none: zero)
    p.momentOut = momentBuf.address();
  }
  runInscatterKernel(lightSamples(lights), p, VS_INSCATTER_LIGHTS, settings, uint32_t(viewerPositions_.size()));
  if (moment) {
    moment->resize(grid_.slotCount() * 9);
    momentBuf.download(moment->data(), moment->size() * sizeof(float));
  }
  if (half)
    ctx_.submitAndWait([&](const ::vk::raii::CommandBuffer& cmd) {
      vk::Recorder r(cmd);
      packer_->record(r, accum, lscat, grid_.slotCount() * 3 * fields);
      r.finish();
    });
  if (!beyondSingle_.empty()) addToInscatter(ordersAddition(beyondSingle_, beyondMoment_));  // packs sigma_t + Lscat too
  else packSigmaLscat(downloadInscatter());
}

std::vector<float> DeviceScene::gatherScattered(const std::vector<LightDirection>& directions,
                                                const std::vector<float>& source, const std::vector<float>& sourceLobe,
                                                const MarchSettings& settings, std::vector<float>* moment) {
  if (source.size() != grid_.slotCount() * 3 || (!sourceLobe.empty() && sourceLobe.size() != source.size() * 3))
    throw std::logic_error("DeviceScene::gatherScattered: the source must hold 3 floats per slot, its lobes 9");
  vk::DeviceBuffer sourceBuf = makeBuffer(ctx_, source, "scattered source");
  vk::DeviceBuffer out(ctx_, source.size() * sizeof(float), "gathered order");
  vk::DeviceBuffer momentBuf;
  gpu::InscatterParams p{};
  p.lscatOut = out.address();
  p.source = sourceBuf.address();
  if (moment) {
    momentBuf = vk::DeviceBuffer(ctx_, source.size() * 3 * sizeof(float), "gathered order's first moment");
    p.momentOut = momentBuf.address();
  }
  const std::vector<gpu::LightSample> samples = lightSamples(directions);
  if (sourceLobe.empty()) {
    runInscatterKernel(samples, p, VS_INSCATTER_GATHER, settings, 0);
  } else {
    // J through its lobes, one direction at a time: each sample then reads one
    // interpolated source, as the isotropic gather does (interpolating the
    // lobes instead cost 1.66x an isotropic order: docs/PERFORMANCE.md).
    std::vector<float> sent;
    for (size_t n = 0; n < directions.size(); ++n) {
      sendThroughLobes(source, sourceLobe, glm::normalize(directions[n].direction), sent);
      sourceBuf.upload(sent.data(), sent.size() * sizeof(float));
      runInscatterKernel({samples[n]}, p, VS_INSCATTER_GATHER, settings, 0, n > 0);
    }
  }
  std::vector<float> values(source.size());
  out.download(values.data(), values.size() * sizeof(float));
  if (moment) {
    moment->resize(source.size() * 3);
    momentBuf.download(moment->data(), moment->size() * sizeof(float));
  }
  return values;
}

std::vector<float> DeviceScene::ordersAddition(const std::vector<float>& beyond, const std::vector<float>& moment) const {
  if (beyond.empty() || moment.empty() || viewerPositions_.empty()) return beyond;
  // Per viewer: the orders' light toward it through the lobe their first moment
  // gives (engine/operators/multiple_scattering.hpp), evaluated as the in-scatter
  // kernel evaluates the single-scattering phase.
  const size_t slots = grid_.slotCount();
  std::vector<float> out(slots * 3 * viewerPositions_.size());
  const glm::dmat4 worldFromGrid = grid_.worldFromGrid();
  for (uint32_t s = 0; s < slots; ++s) {
    const double g = anisotropyHost_.empty() ? anisotropy_ : double(anisotropyHost_[s]);
    const glm::dvec3 xWorld(worldFromGrid * glm::dvec4(glm::dvec3(grid_.voxelOfSlot(s)), 1.0));
    for (int c = 0; c < 3; ++c) {
      const size_t i = size_t(s) * 3 + c, m = size_t(c) * slots * 3 + size_t(s) * 3;
      const glm::dvec3 mu = orderLobe(g, glm::dvec3(moment[m], moment[m + 1], moment[m + 2]), beyond[i]);
      for (size_t v = 0; v < viewerPositions_.size(); ++v)
        out[v * slots * 3 + i] = float(beyond[i] * lobeFactor(mu, glm::normalize(xWorld - viewerPositions_[v])));
    }
  }
  return out;
}

void DeviceScene::setMultipleScattering(const std::vector<double>& beyondSingle, const std::vector<double>& moment) {
  if (beyondSingle.size() != grid_.slotCount() * 3 || (!moment.empty() && moment.size() != beyondSingle.size() * 3))
    throw std::logic_error("DeviceScene::setMultipleScattering: 3 values per slot, and 9 of the moment");
  // Replaces the orders set before (a later pass of a solve sets its own):
  // the field gains the difference, so the single-scattering part is kept.
  const std::vector<float> before = ordersAddition(beyondSingle_, beyondMoment_);
  beyondSingle_.assign(beyondSingle.begin(), beyondSingle.end());
  beyondMoment_.assign(moment.begin(), moment.end());
  const std::vector<float> after = ordersAddition(beyondSingle_, beyondMoment_);
  // Either is one field for every viewer or one per viewer.
  std::vector<float> change(std::max(before.size(), after.size()));
  for (size_t i = 0; i < change.size(); ++i)
    change[i] = after[i % after.size()] - (before.empty() ? 0.0f : before[i % before.size()]);
  addToInscatter(change);
}

void DeviceScene::addToInscatter(const std::vector<float>& add) {
  std::vector<float> all = downloadInscatter();
  if (all.size() % add.size() != 0) throw std::logic_error("DeviceScene::addToInscatter: one field or one per viewer");
  for (size_t i = 0; i < all.size(); ++i) all[i] += add[i % add.size()];
  uploadField(lscat, storage_.lscat, all);
  packSigmaLscat(all);
}

std::vector<float> DeviceScene::downloadInscatter() const {
  std::vector<float> out(grid_.slotCount() * 3 * inscatterFieldCount());
  if (storage_.lscat == Precision::Fp16) {
    std::vector<uint32_t> words((out.size() + 1) / 2);
    lscat.download(words.data(), words.size() * sizeof(uint32_t));
    for (size_t i = 0; i < out.size(); ++i) out[i] = floatFromHalfBits(uint16_t(words[i / 2] >> (16 * (i & 1))));
    return out;
  }
  lscat.download(out.data(), out.size() * sizeof(float));
  return out;
}

}  // namespace volstyle
