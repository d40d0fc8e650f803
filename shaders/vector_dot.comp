#version 460
#extension GL_GOOGLE_include_directive : require
// Partial reductions: each workgroup reduces VS_DOT_GROUP * VS_DOT_PER_THREAD
// elements and writes one float; the host adds the partials in double. No float
// atomics here, so reductions are deterministic from run to run.
#include "volstyle/common.glsl"
layout(local_size_x = VS_DOT_GROUP) in;
layout(push_constant) uniform Push { ReducePush pc; };
shared float partial[VS_DOT_GROUP];

void main() {
  uint group = gl_WorkGroupID.x + gl_NumWorkGroups.x * gl_WorkGroupID.y;
  uint base = group * (VS_DOT_GROUP * VS_DOT_PER_THREAD);
  uint t = gl_LocalInvocationID.x;
  FloatRef a = FloatRef(pc.a);
  FloatRef b = FloatRef(pc.b);
  float s = (pc.op == VS_RED_DOT) ? 0.0 : 3.0e38;
  for (uint k = 0u; k < VS_DOT_PER_THREAD; ++k) {
    uint i = base + k * VS_DOT_GROUP + t;
    if (i >= pc.count) break;
    if (pc.op == VS_RED_DOT) {
      s += a.v[i] * b.v[i];
    } else {
      // largest step along b from a that stays within [lower, upper]
      float d = b.v[i];
      float lim = 3.0e38;
      if (d > 0.0) lim = (FloatRef(pc.upper).v[i] - a.v[i]) / d;
      else if (d < 0.0) lim = (FloatRef(pc.lower).v[i] - a.v[i]) / d;
      s = min(s, max(lim, 0.0));
    }
  }
  partial[t] = s;
  barrier();
  for (uint stride = VS_DOT_GROUP / 2u; stride > 0u; stride >>= 1) {
    if (t < stride) partial[t] = (pc.op == VS_RED_DOT) ? partial[t] + partial[t + stride]
                                                       : min(partial[t], partial[t + stride]);
    barrier();
  }
  if (t == 0u) FloatRef(pc.partials).v[group] = partial[0];
}
