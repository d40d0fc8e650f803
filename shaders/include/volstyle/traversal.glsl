// How a ray is cut into samples (t, dt): the device twin of
// engine/operators/traversal.hpp (read the rules there). The march body in
// ray_march.comp and inscatter.comp consumes samples from a SampleIter and is the
// same for every traversal, forward and adjoint, so W and Wᵀ see the same samples.
//  VS_TRAVERSAL_MARCH: n equal steps, midpoint samples.
//  VS_TRAVERSAL_EXACT: Amanatides-Woo over the basis cells; box: one sample per
//    voxel segment (exact); trilinear: ceil(length / stepIndex) parts per cell
//    segment, 2 Gauss-Legendre nodes each (exact optical depth).
#ifndef VOLSTYLE_TRAVERSAL_GLSL
#define VOLSTYLE_TRAVERSAL_GLSL

const float VS_GAUSS_NODE0 = 0.21132486540518711775;
const float VS_GAUSS_NODE1 = 0.78867513459481288225;

struct SampleIter {
  int traversal;
  int basis;
  vec3 os;          // ray origin in the cell lattice (box: shifted by +0.5)
  vec3 d;           // index-space direction
  float t1;         // end of the ray segment
  float indexPerT;
  float stepIndex;
  // march
  float t0;
  float dt;
  int j;
  int n;
  // exact
  ivec3 bound;      // next lattice plane per axis
  ivec3 stepDir;
  vec3 invD;
  float tSeg;       // where the next cell segment starts
  float segA;       // current part: [segA, segA + h * parts)
  float h;
  int part;
  int parts;
  int node;         // trilinear: which Gauss node of the part comes next
};

// (Re)starts the exact traversal at ray parameter t (used at the start and after
// an empty-space jump).
void iterRestartExact(inout SampleIter it, float t) {
  vec3 p = it.os + it.d * t;
  for (int a = 0; a < 3; ++a) {
    if (it.d[a] > 0.0) {
      it.stepDir[a] = 1;
      it.bound[a] = int(floor(p[a])) + 1;
    } else if (it.d[a] < 0.0) {
      it.stepDir[a] = -1;
      it.bound[a] = int(ceil(p[a])) - 1;
    } else {
      it.stepDir[a] = 0;
      it.bound[a] = 0;
    }
  }
  it.tSeg = t;
  it.part = 0;
  it.parts = 0;
  it.node = 0;
}

SampleIter iterBegin(int traversal, int basis, vec3 o, vec3 d, float t0, float t1, float indexPerT, float stepIndex) {
  SampleIter it;
  it.traversal = traversal;
  it.basis = basis;
  it.os = o + (basis == VS_BASIS_BOX ? 0.5 : 0.0);
  it.d = d;
  it.t1 = t1;
  it.indexPerT = indexPerT;
  it.stepIndex = stepIndex;
  it.t0 = t0;
  it.n = (t1 > t0) ? max(1, int(ceil((t1 - t0) * indexPerT / stepIndex))) : 0;
  it.dt = (t1 - t0) / float(max(it.n, 1));
  it.j = 0;
  it.invD = vec3(1.0) / d;  // only read on axes with stepDir != 0
  iterRestartExact(it, t0);
  if (!(t1 > t0)) it.tSeg = t1;
  return it;
}

float iterCrossing(SampleIter it, int a) {
  return it.stepDir[a] == 0 ? 3.4e38 : (float(it.bound[a]) - it.os[a]) * it.invD[a];
}

// March traversal: where sample j lies on the ray (the adjoint gather finds a
// cell's samples by index with it).
float iterMarchT(SampleIter it, int j) { return it.t0 + (float(j) + 0.5) * it.dt; }

// The next sample, or false at the end of the ray.
bool iterNext(inout SampleIter it, out float t, out float dt) {
  if (it.traversal == VS_TRAVERSAL_MARCH) {
    if (it.j >= it.n) return false;
    t = iterMarchT(it, it.j);
    dt = it.dt;
    ++it.j;
    return true;
  }
  while (it.part >= it.parts) {
    if (!(it.tSeg < it.t1)) return false;
    float cx = iterCrossing(it, 0), cy = iterCrossing(it, 1), cz = iterCrossing(it, 2);
    int a = (cx <= cy && cx <= cz) ? 0 : (cy <= cz ? 1 : 2);
    float tn = min(min(cx, min(cy, cz)), it.t1);
    it.bound[a] += it.stepDir[a];
    if (tn > it.tSeg) {  // else: a lattice plane the start rounded onto
      it.segA = it.tSeg;
      it.parts = (it.basis == VS_BASIS_BOX) ? 1 : max(1, int(ceil((tn - it.tSeg) * it.indexPerT / it.stepIndex)));
      it.h = (tn - it.tSeg) / float(it.parts);
      it.part = 0;
      it.node = 0;
      it.tSeg = tn;
    }
  }
  if (it.basis == VS_BASIS_BOX) {
    t = it.segA + 0.5 * it.h;
    dt = it.h;
    ++it.part;
    return true;
  }
  float base = it.segA + float(it.part) * it.h;
  t = base + (it.node == 0 ? VS_GAUSS_NODE0 : VS_GAUSS_NODE1) * it.h;
  dt = 0.5 * it.h;
  if (it.node == 0) {
    it.node = 1;
  } else {
    it.node = 0;
    ++it.part;
  }
  return true;
}

// Empty-space skipping: continue with the first sample past tExit. `t` is the
// sample just taken; march keeps its sample positions (the same j -> t map as
// without skipping), exact restarts the cell walk at tExit.
void iterSkipTo(inout SampleIter it, float t, float tExit) {
  if (it.traversal == VS_TRAVERSAL_MARCH) {
    int next = int(floor((tExit - it.t0) / it.dt - 0.5)) + 1;
    it.j = max(next, it.j);
    return;
  }
  if (tExit > t) iterRestartExact(it, min(tExit, it.t1));
}

#endif
