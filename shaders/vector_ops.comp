#version 460
#extension GL_GOOGLE_include_directive : require
// Elementwise vector operations of the solver. The op is a specialization
// constant (one pipeline per op), so each pipeline is a branch-free loop body
// rather than a switch over a push-constant op code (volstyle_bench's "vector
// work per iteration" shows the effect).
#include "volstyle/common.glsl"
layout(local_size_x = 256) in;
layout(constant_id = 0) const uint OP = VS_VOP_AXPBY;
layout(push_constant) uniform Push { VectorOpPush pc; };

void main() {
  uint i = linearInvocation();
  if (i >= pc.count) return;
  FloatRef y = FloatRef(pc.y);
  if (OP == VS_VOP_AXPBY) {
    float xv = pc.alpha == 0.0 ? 0.0 : FloatRef(pc.x).v[i];
    float yv = pc.beta == 0.0 ? 0.0 : y.v[i];  // beta == 0 overwrites, even NaN
    y.v[i] = pc.alpha * xv + pc.beta * yv;
  } else if (OP == VS_VOP_MUL) {
    y.v[i] = FloatRef(pc.x).v[i] * y.v[i];
  } else if (OP == VS_VOP_FILL) {
    y.v[i] = pc.alpha;
  } else if (OP == VS_VOP_CLAMP) {
    y.v[i] = clamp(y.v[i], FloatRef(pc.lower).v[i], FloatRef(pc.upper).v[i]);
  } else if (OP == VS_VOP_FREE) {
    float xv = FloatRef(pc.x).v[i], g = y.v[i];
    bool heldBelow = xv <= FloatRef(pc.lower).v[i] && g > 0.0;
    bool heldAbove = xv >= FloatRef(pc.upper).v[i] && g < 0.0;
    FloatRef(pc.z).v[i] = (heldBelow || heldAbove) ? 0.0 : 1.0;
  } else if (OP == VS_VOP_INTERIOR) {
    float xv = FloatRef(pc.x).v[i];
    y.v[i] = (xv > FloatRef(pc.lower).v[i] && xv < FloatRef(pc.upper).v[i]) ? 1.0 : 0.0;
  }
}
