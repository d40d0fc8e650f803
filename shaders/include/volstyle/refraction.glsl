// Curved camera rays (issue 7 item 4, paper §5.1): forward Euler of the ray
// equation d/ds (n dx/ds) = ∇n with the momentum v = n dx/ds (Ihrke et al. 2007).
// The device twin of engine/operators/refraction.hpp (read the rules there):
//   x += h u, u = A^-1 v / n(x)    (x: grid index space)
//   v += h A^-T ∇n(x)               (v: world space; ∇n of the trilinear interpolant)
// h is the straight march's world step of this ray, so a constant n reproduces
// the straight march's samples up to rounding; one sample per step at the chord
// midpoint, weight = the chord's world length; the step leaving the support box
// is cut at the exit. Used by ray_march.comp when VS_SC_REFRACT = 1, for W, Wᵀ
// and the render alike (the path does not depend on the unknowns).
#ifndef VOLSTYLE_REFRACTION_GLSL
#define VOLSTYLE_REFRACTION_GLSL

layout(buffer_reference, std430, buffer_reference_align = 16) readonly buffer RefractionParamsRef { RefractionParams p; };

struct RefractRay {
  vec3 x;      // grid space, start of the next step
  vec3 v;      // world momentum n dx/ds
  float h;     // world step
  int steps;
  bool done;
};

// n and its analytic gradient (grid units) at p: trilinear between voxel
// centres, clamped to the boundary value beyond them (gradient 0 along a clamped axis).
float refractIndexAndGradient(FloatRef index, ivec3 dims, vec3 p, out vec3 grad) {
  vec3 hi = vec3(dims - 1);
  vec3 q = clamp(p, vec3(0.0), hi);
  ivec3 i0 = min(ivec3(floor(q)), dims - 2);
  vec3 f = q - vec3(i0);
  vec3 inside = vec3(greaterThan(p, vec3(0.0))) * vec3(lessThan(p, hi));
  float n = 0.0;
  vec3 g = vec3(0.0);
  for (int c = 0; c < 8; ++c) {
    ivec3 o = ivec3(c & 1, (c >> 1) & 1, (c >> 2) & 1);
    ivec3 v = i0 + o;
    float val = index.v[v.x + dims.x * (v.y + dims.y * v.z)];
    vec3 w = mix(1.0 - f, f, vec3(o));
    vec3 dw = mix(vec3(-1.0), vec3(1.0), vec3(o));
    n += w.x * w.y * w.z * val;
    g += val * vec3(dw.x * w.y * w.z, w.x * dw.y * w.z, w.x * w.y * dw.z);
  }
  grad = g * inside;
  return n;
}

vec3 refractRows(vec4 m[3], vec3 a) { return vec3(dot(m[0].xyz, a), dot(m[1].xyz, a), dot(m[2].xyz, a)); }
// (rows)ᵀ a
vec3 refractRowsT(vec4 m[3], vec3 a) { return m[0].xyz * a.x + m[1].xyz * a.y + m[2].xyz * a.z; }

// The ray entering the support box at grid point x0 with grid-space direction
// dir (any length) and world step h.
RefractRay refractBegin(RefractionParams R, ivec3 dims, vec3 x0, vec3 dir, float h) {
  RefractRay r;
  vec3 grad;
  float n = refractIndexAndGradient(FloatRef(R.index), dims, x0, grad);
  r.x = x0;
  r.v = n * normalize(refractRows(R.worldFromIndex, dir));
  r.h = h;
  r.steps = 0;
  r.done = false;
  return r;
}

// Fraction of the chord x -> xe inside [lo, hi] (x inside).
float refractChordInside(vec3 x, vec3 xe, vec3 lo, vec3 hi) {
  float s = 1.0;
  for (int a = 0; a < 3; ++a) {
    if (xe[a] > hi[a]) s = min(s, (hi[a] - x[a]) / (xe[a] - x[a]));
    if (xe[a] < lo[a]) s = min(s, (lo[a] - x[a]) / (xe[a] - x[a]));
  }
  return clamp(s, 0.0, 1.0);
}

// The next sample (p grid space, ds world length), or false at the end of the ray.
bool refractNext(inout RefractRay r, RefractionParams R, ivec3 dims, vec3 lo, vec3 hi, out vec3 p, out float ds) {
  while (!r.done) {
    if (r.steps >= int(R.maxSteps)) {
      r.done = true;
      break;
    }
    ++r.steps;
    vec3 grad;
    float n = refractIndexAndGradient(FloatRef(R.index), dims, r.x, grad);
    vec3 u = refractRows(R.indexFromWorld, r.v) / n;
    float s = refractChordInside(r.x, r.x + r.h * u, lo, hi);
    float hs = r.h * s;
    p = r.x + (0.5 * hs) * u;
    ds = hs * length(r.v) / n;
    r.v += hs * refractRowsT(R.indexFromWorld, grad);
    r.x += hs * u;
    if (s < 1.0) r.done = true;
    if (hs > 0.0) return true;
  }
  return false;
}

// The exit direction in the environment map's frame (background lookup).
vec3 refractExitEnv(RefractRay r, RefractionParams R) { return refractRows(R.envFromWorld, r.v); }

#endif
