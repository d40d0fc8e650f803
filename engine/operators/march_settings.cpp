#include "operators/march_settings.hpp"

#include "core/errors.hpp"

namespace volstyle {

const char* name(Linearisation l) {
  switch (l) {
    case Linearisation::Emission: return "emission";
    case Linearisation::Albedo: return "albedo";
    case Linearisation::Joint: return "emission+albedo";
    case Linearisation::Extinction: return "extinction";
  }
  return "?";
}

Linearisation parseLinearisation(const std::string& s) {
  if (s == "emission") return Linearisation::Emission;
  if (s == "albedo") return Linearisation::Albedo;
  if (s == "emission+albedo" || s == "joint") return Linearisation::Joint;
  if (s == "extinction") return Linearisation::Extinction;
  throw SettingError("unknowns must be emission, albedo, emission+albedo or extinction, got \"" + s + "\"");
}

std::vector<int32_t> marchSpecConstants(const MarchSettings& s, int mode, bool readsHalfUnknown, bool refracts) {
  return {mode,                                                                               // VS_SC_MODE
          int32_t(s.basis),                                                                   // VS_SC_BASIS
          s.naive ? 0 : 1,                                                                    // VS_SC_FAST
          int32_t(s.traversal),                                                               // VS_SC_TRAVERSAL
          int32_t(s.storage.halfMask() & (readsHalfUnknown ? ~0u : ~uint32_t(VS_HALF_UNKNOWN))),  // VS_SC_PRECISION
          refracts ? 1 : 0,                                                                   // VS_SC_REFRACT
          s.wideLoads ? 1 : 0};                                                               // VS_SC_WIDE_LOADS
}

Basis parseBasis(const std::string& s) {
  if (s == "trilinear") return Basis::Trilinear;
  if (s == "box") return Basis::Box;
  throw SettingError("basis must be trilinear or box, got \"" + s + "\"");
}

const char* name(Traversal t) { return t == Traversal::Exact ? "exact" : "march"; }

Traversal parseTraversal(const std::string& s) {
  if (s == "march") return Traversal::March;
  if (s == "exact") return Traversal::Exact;
  throw SettingError("traversal must be march or exact, got \"" + s + "\"");
}

}  // namespace volstyle
