#include "operators/cpu_twin.hpp"

#include "operators/refraction_setup.hpp"
#include "operators/traversal.hpp"
#include "scene/phase.hpp"

#include <algorithm>
#include <cmath>
#include <limits>

namespace volstyle {

CpuTwin::CpuTwin(const Medium& medium, const EnvironmentMap& env, std::vector<Camera> views, MarchSettings settings)
    : medium_(medium), env_(env), views_(std::move(views)), settings_(settings) {
  for (const auto& v : views_) {
    pixelOffset_.push_back(pixelCount_);
    pixelCount_ += v.pixelCount();
  }
  lscat_.assign(medium_.grid.slotCount() * 3 * (viewDependent() ? views_.size() : 1), 0.0);
  const StoragePrecision& st = settings_.storage;
  if (st.sigmaT == Precision::Fp16 || st.emission == Precision::Fp16 || st.albedo == Precision::Fp16) {
    stored_ = std::make_unique<Medium>(medium_);
    auto round = [](Precision p, VoxelField& f) {
      for (float& v : f.values) v = stored(p, v);
    };
    round(st.sigmaT, stored_->sigmaT);
    round(st.emission, stored_->emission);
    round(st.albedo, stored_->albedo);
  }
  refraction_ = refractionGeometry(medium_, settings_);
}

void CpuTwin::roundInscatterToStorage() {
  if (settings_.storage.lscat != Precision::Fp16) return;
  for (double& v : lscat_) v = roundToHalf(float(v));
}

void CpuTwin::setInscatter(std::vector<double> lscat) {
  lscat_ = std::move(lscat);
  roundInscatterToStorage();
}

void CpuTwin::basisTaps(glm::dvec3 p, Taps& out) const {
  const auto& g = medium_.grid;
  if (settings_.basis == Basis::Box) {
    out.tap[0] = {g.slot(glm::ivec3(glm::floor(p + 0.5))), 1.0};
    out.count = 1;
    return;
  }
  glm::dvec3 fl = glm::floor(p);
  glm::ivec3 v0(fl);
  glm::dvec3 f = p - fl;
  out.count = 8;
  for (int c = 0; c < 8; ++c) {
    glm::ivec3 o(c & 1, (c >> 1) & 1, (c >> 2) & 1);
    double w = (o.x ? f.x : 1 - f.x) * (o.y ? f.y : 1 - f.y) * (o.z ? f.z : 1 - f.z);
    out.tap[c] = {g.slot(v0 + o), w};
  }
}

double CpuTwin::sampleScalar(const VoxelField& f, const Taps& t) const {
  double s = 0;
  for (int i = 0; i < t.count; ++i)
    if (t.tap[i].slot != kInvalidSlot) s += t.tap[i].weight * f.at(t.tap[i].slot);
  return s;
}

glm::dvec3 CpuTwin::sampleRGB(const std::vector<double>& f, size_t base, const Taps& t) const {
  glm::dvec3 s(0.0);
  for (int i = 0; i < t.count; ++i) {
    if (t.tap[i].slot == kInvalidSlot) continue;
    size_t k = base + size_t(t.tap[i].slot) * 3;
    s += t.tap[i].weight * glm::dvec3(f[k], f[k + 1], f[k + 2]);
  }
  return s;
}

glm::dvec3 CpuTwin::sampleRGB(const VoxelField& f, const Taps& t) const {
  glm::dvec3 s(0.0);
  for (int i = 0; i < t.count; ++i) {
    if (t.tap[i].slot == kInvalidSlot) continue;
    uint32_t k = t.tap[i].slot;
    s += t.tap[i].weight * glm::dvec3(f.at(k, 0), f.at(k, 1), f.at(k, 2));
  }
  return s;
}

template <class Visit>
double CpuTwin::marchPixel(size_t view, int px, int py, bool needsTransmittance, Visit&& visit,
                           glm::dvec3* exitDirWorld) const {
  const Camera& cam = views_[view];
  glm::dmat4 gridFromCamera = medium_.grid.gridFromWorld() * cam.worldFromCamera;
  glm::dvec3 dirCam = cam.directionCamera(px, py);
  glm::dvec3 origin(gridFromCamera[3]);
  glm::dvec3 dir = glm::dmat3(gridFromCamera) * dirCam;
  double worldPerT = glm::length(dirCam);
  double indexPerT = glm::length(dir);
  auto [lo, hi] = basisSupport(settings_.basis, medium_.grid.dims());
  auto [t0, t1] = intersectBox(origin, dir, lo, hi);
  t0 = std::max(t0, 0.0);
  double T = 1.0, tau = 0.0;
  bool terminated = false;
  Taps taps;
  auto sampleAt = [&](glm::dvec3 p, double ds) {
    if (terminated) return;
    basisTaps(p, taps);
    if (!needsTransmittance) {
      visit(taps, 0.0, ds);
      return;
    }
    // Same structure as ray_march.comp: T_j = exp(-tau_j), alpha_j = 1 - exp(-sigma_j ds).
    double sigmaDs = sampleScalar(fields().sigmaT, taps) * ds;
    double wT = T * -std::expm1(-sigmaDs);
    if (wT > 0.0) visit(taps, wT, ds);
    tau += sigmaDs;
    T = std::exp(-tau);
    if (T < settings_.minTransmittance) terminated = true;
  };
  if (exitDirWorld) *exitDirWorld = glm::dmat3(medium_.grid.worldFromGrid()) * dir;
  if (refraction_ && t1 > t0) {
    // The curved ray, with the straight march's step of this ray (refraction.hpp).
    const int n = std::max(1, int(std::ceil((t1 - t0) * indexPerT / settings_.stepIndex())));
    const double h = (t1 - t0) / n * worldPerT;
    RefractedExit exit = traceRefractedRay(*refraction_, origin + dir * t0, glm::normalize(refraction_->worldFromGrid * dir),
                                           h, [&](glm::dvec3 p, double ds) {
                                             sampleAt(p, ds);
                                             return !terminated;
                                           });
    if (exitDirWorld) *exitDirWorld = exit.directionWorld;
  } else {
    forEachSample(settings_, origin, dir, t0, t1, indexPerT,
                  [&](double t, double dt) { sampleAt(origin + dir * t, dt * worldPerT); });
  }
  return terminated ? 0.0 : T;
}

const std::vector<double>& CpuTwin::computeInscatter(const std::vector<LightDirection>& lights) {
  const auto& g = medium_.grid;
  glm::dmat3 gridFromWorldLin(g.gridFromWorld());
  const size_t fieldCount = viewDependent() ? views_.size() : 1;
  lscat_.assign(g.slotCount() * 3 * fieldCount, 0.0);
  moment_.assign(viewDependent() ? 0 : g.slotCount() * 9, 0.0);
  MarchSettings shadow = settings_;
  shadow.stepsPerVoxel = 1.0 / settings_.shadowStepIndex();
  Taps taps;
  std::vector<glm::dvec3> L(fieldCount), rayDir(fieldCount);
  for (uint32_t s = 0; s < g.slotCount(); ++s) {
    glm::dvec3 x(g.voxelOfSlot(s));
    const glm::dvec3 xWorld(g.worldFromGrid() * glm::dvec4(x, 1.0));
    for (size_t v = 0; v < fieldCount; ++v) {
      L[v] = glm::dvec3(0.0);
      if (viewDependent()) rayDir[v] = glm::normalize(xWorld - glm::dvec3(views_[v].worldFromCamera[3]));
    }
    glm::dvec3 moment[3] = {};
    for (const auto& light : lights) {
      glm::dvec3 dir = gridFromWorldLin * light.direction;  // world length per t = 1 (unit direction)
      auto [lo, hi] = basisSupport(settings_.basis, g.dims());
      auto [t0, t1] = intersectBox(x, dir, lo, hi);
      double tau = 0.0;
      forEachSample(shadow, x, dir, 0.0, t1, glm::length(dir), [&](double t, double dt) {
        basisTaps(x + dir * t, taps);
        tau += sampleScalar(fields().sigmaT, taps) * dt;
      });
      const glm::dvec3 lit = light.weight * std::exp(-tau);
      const glm::dvec3 towardLight = glm::normalize(light.direction);
      if (!viewDependent()) {
        L[0] += lit;
        for (int c = 0; c < 3; ++c) moment[c] += lit[c] * towardLight;
        continue;
      }
      for (size_t v = 0; v < fieldCount; ++v)
        L[v] += lit * hgOverIsotropic(medium_.anisotropyAt(s), glm::dot(towardLight, rayDir[v]));
    }
    for (size_t v = 0; v < fieldCount; ++v)
      for (int c = 0; c < 3; ++c) lscat_[v * g.slotCount() * 3 + size_t(s) * 3 + c] = L[v][c];
    if (!viewDependent())
      for (int c = 0; c < 3; ++c)
        for (int k = 0; k < 3; ++k) moment_[c * g.slotCount() * 3 + size_t(s) * 3 + k] = moment[c][k];
  }
  roundInscatterToStorage();
  return lscat_;
}

void CpuTwin::addScatteringOrders(const std::vector<double>& beyond, const std::vector<double>& moment) {
  const auto& g = medium_.grid;
  const size_t slots = g.slotCount(), fields = lscat_.size() / (slots * 3);
  const bool phased = viewDependent() && !moment.empty();
  for (uint32_t s = 0; s < slots; ++s) {
    const glm::dvec3 xWorld(g.worldFromGrid() * glm::dvec4(glm::dvec3(g.voxelOfSlot(s)), 1.0));
    for (size_t c = 0; c < 3; ++c) {
      const size_t i = size_t(s) * 3 + c, m = c * slots * 3 + size_t(s) * 3;
      const glm::dvec3 mu =
          phased ? orderLobe(medium_.anisotropyAt(s), glm::dvec3(moment[m], moment[m + 1], moment[m + 2]), beyond[i])
                 : glm::dvec3(0.0);
      for (size_t v = 0; v < fields; ++v)
        lscat_[v * slots * 3 + i] +=
            beyond[i] * (phased ? lobeFactor(mu, glm::normalize(xWorld - glm::dvec3(views_[v].worldFromCamera[3]))) : 1.0);
    }
  }
}

GatheredOrder CpuTwin::gatherScattered(const std::vector<LightDirection>& directions, const std::vector<double>& source,
                                       const std::vector<double>& sourceLobe) const {
  const auto& g = medium_.grid;
  glm::dmat3 gridFromWorldLin(g.gridFromWorld());
  GatheredOrder out;
  out.inscatter.assign(g.slotCount() * 3, 0.0);
  out.moment.assign(g.slotCount() * 9, 0.0);
  // With lobes, J as sent toward each direction (DeviceScene::gatherScattered's order of evaluation).
  std::vector<std::vector<double>> sent(sourceLobe.empty() ? 0 : directions.size());
  for (size_t n = 0; n < sent.size(); ++n)
    sendThroughLobes(source, sourceLobe, glm::normalize(directions[n].direction), sent[n]);
  MarchSettings shadow = settings_;
  shadow.stepsPerVoxel = 1.0 / settings_.shadowStepIndex();
  Taps taps;
  for (uint32_t s = 0; s < g.slotCount(); ++s) {
    glm::dvec3 x(g.voxelOfSlot(s));
    glm::dvec3 L(0.0), moment[3] = {};
    for (size_t n = 0; n < directions.size(); ++n) {
      const LightDirection& d = directions[n];
      glm::dvec3 dir = gridFromWorldLin * d.direction;  // world length per t = 1 (unit direction)
      const glm::dvec3 towardLight = glm::normalize(d.direction);
      auto [lo, hi] = basisSupport(settings_.basis, g.dims());
      auto [t0, t1] = intersectBox(x, dir, lo, hi);
      double tau = 0.0;
      glm::dvec3 gathered(0.0);
      forEachSample(shadow, x, dir, 0.0, t1, glm::length(dir), [&](double t, double dt) {
        basisTaps(x + dir * t, taps);
        const double sigmaDs = sampleScalar(fields().sigmaT, taps) * dt;
        // The camera march's weights: T_j = exp(-tau before j), alpha_j = 1 - exp(-sigma_j ds).
        if (sigmaDs > 0.0) {
          const std::vector<double>& j = sourceLobe.empty() ? source : sent[n];
          gathered += std::exp(-tau) * -std::expm1(-sigmaDs) * sampleRGB(j, 0, taps);
        }
        tau += sigmaDs;
      });
      L += d.weight * gathered;
      for (int c = 0; c < 3; ++c) moment[c] += d.weight[c] * gathered[c] * towardLight;
    }
    for (int c = 0; c < 3; ++c) {
      out.inscatter[size_t(s) * 3 + c] = L[c];
      for (int k = 0; k < 3; ++k) out.moment[c * g.slotCount() * 3 + size_t(s) * 3 + k] = moment[c][k];
    }
  }
  return out;
}

std::vector<double> CpuTwin::render() const {
  std::vector<double> out(residualSize(), 0.0);
  for (size_t v = 0; v < views_.size(); ++v) {
    const Camera& cam = views_[v];
    for (int py = 0; py < cam.height; ++py)
      for (int px = 0; px < cam.width; ++px) {
        glm::dvec3 acc(0.0), exitDir;
        double T = marchPixel(
            v, px, py, true,
            [&](const Taps& t, double wT, double) {
              acc += wT * (sampleRGB(fields().emission, t) + sampleRGB(fields().albedo, t) * sampleRGB(lscat_, inscatterBase(v), t));
            },
            &exitDir);
        glm::dvec3 bg = env_.radiance(refraction_ ? exitDir : glm::dmat3(cam.worldFromCamera) * cam.directionCamera(px, py));
        size_t k = (pixelOffset_[v] + size_t(py) * cam.width + px) * kPixelComponents;
        for (int c = 0; c < 3; ++c) out[k + c] = acc[c] + T * bg[c];
        out[k + 3] = T;
      }
  }
  return out;
}

std::vector<double> CpuTwin::applyW(Linearisation l, const std::vector<double>& xIn) const {
  // fp16 unknowns: the device packs its fp32 x to halves before the march.
  std::vector<double> xHalf;
  if (settings_.storage.unknown == Precision::Fp16) {
    xHalf.resize(xIn.size());
    for (size_t i = 0; i < xIn.size(); ++i) xHalf[i] = roundToHalf(float(xIn[i]));
  }
  const std::vector<double>& x = xHalf.empty() ? xIn : xHalf;
  std::vector<double> y(residualSize(), 0.0);
  const size_t albedoBase = l == Linearisation::Joint ? medium_.grid.slotCount() * 3 : 0;
  const bool needsT = l != Linearisation::Extinction;
  for (size_t v = 0; v < views_.size(); ++v) {
    const Camera& cam = views_[v];
    for (int py = 0; py < cam.height; ++py)
      for (int px = 0; px < cam.width; ++px) {
        glm::dvec3 acc(0.0);
        marchPixel(v, px, py, needsT, [&](const Taps& t, double wT, double ds) {
          switch (l) {
            case Linearisation::Extinction: acc += ds * sampleRGB(x, 0, t); break;
            case Linearisation::Emission: acc += wT * sampleRGB(x, 0, t); break;
            case Linearisation::Albedo: acc += wT * sampleRGB(lscat_, inscatterBase(v), t) * sampleRGB(x, 0, t); break;
            case Linearisation::Joint:
              acc += wT * sampleRGB(x, 0, t) + wT * sampleRGB(lscat_, inscatterBase(v), t) * sampleRGB(x, albedoBase, t);
              break;
          }
        });
        size_t k = (pixelOffset_[v] + size_t(py) * cam.width + px) * kPixelComponents;
        for (int c = 0; c < 3; ++c) y[k + c] = acc[c];
      }
  }
  return y;
}

std::vector<double> CpuTwin::applyWt(Linearisation l, const std::vector<double>& y) const {
  std::vector<double> x(unknownSize(l), 0.0);
  const size_t albedoBase = l == Linearisation::Joint ? medium_.grid.slotCount() * 3 : 0;
  const bool needsT = l != Linearisation::Extinction;
  auto scatter = [&](const Taps& t, size_t base, glm::dvec3 yw) {
    for (int i = 0; i < t.count; ++i) {
      if (t.tap[i].slot == kInvalidSlot) continue;
      size_t k = base + size_t(t.tap[i].slot) * 3;
      for (int c = 0; c < 3; ++c) x[k + c] += yw[c] * t.tap[i].weight;
    }
  };
  for (size_t v = 0; v < views_.size(); ++v) {
    const Camera& cam = views_[v];
    for (int py = 0; py < cam.height; ++py)
      for (int px = 0; px < cam.width; ++px) {
        size_t k = (pixelOffset_[v] + size_t(py) * cam.width + px) * kPixelComponents;
        glm::dvec3 yk(y[k], y[k + 1], y[k + 2]);
        if (yk == glm::dvec3(0.0)) continue;
        marchPixel(v, px, py, needsT, [&](const Taps& t, double wT, double ds) {
          switch (l) {
            case Linearisation::Extinction: scatter(t, 0, yk * ds); break;
            case Linearisation::Emission: scatter(t, 0, yk * wT); break;
            case Linearisation::Albedo: scatter(t, 0, yk * wT * sampleRGB(lscat_, inscatterBase(v), t)); break;
            case Linearisation::Joint:
              scatter(t, 0, yk * wT);
              scatter(t, albedoBase, yk * wT * sampleRGB(lscat_, inscatterBase(v), t));
              break;
          }
        });
      }
  }
  return x;
}

}  // namespace volstyle
