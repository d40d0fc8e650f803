#version 460
#extension GL_GOOGLE_include_directive : require
// fp32 -> packed halves, one thread per output word: the in-scatter field after
// its fp32 accumulation, and the solver's unknown vector before each forward W
// when the unknowns are stored as fp16 (VS_HALF_*). Rounding: halfBits (common.glsl).
#include "volstyle/common.glsl"
layout(local_size_x = 256) in;
layout(push_constant) uniform Push { PackHalfPush pc; };

void main() {
  uint w = linearInvocation();
  uint i = w * 2u;
  if (i >= pc.count) return;
  FloatRef values = FloatRef(pc.values);
  uint lo = halfBits(values.v[i]);
  uint hi = i + 1u < pc.count ? halfBits(values.v[i + 1u]) : 0u;
  UintRef(pc.words).v[w] = lo | (hi << 16);
}
