// Dot-product test <W x, y> = <x, Wᵀ y> for every linearisation and both bases,
// on the device (float, atomics) and on the CPU twin (double); ray marching,
// fast path (the default). Exact traversal: tests/accuracy/test_exact_traversal.cpp.
#include "device_fixture.hpp"
#include "dot_product_check.hpp"

namespace volstyle::test {
namespace {

struct DotCase {
  Linearisation lin;
  Basis basis;
};

class DotProductTest : public DeviceTest, public ::testing::WithParamInterface<DotCase> {};

TEST_P(DotProductTest, AdjointIsExactTranspose) {
  const auto [lin, basis] = GetParam();
  const DotProductErrors e = checkDotProduct(standardDotProductScene(), {.stepsPerVoxel = 1.5, .basis = basis}, lin);
  EXPECT_GT(e.scale, 0.0);
  EXPECT_LE(e.twin, 1e-12);
  EXPECT_LE(e.device, 1e-5);
}

INSTANTIATE_TEST_SUITE_P(AllLinearisations, DotProductTest,
                         ::testing::Values(DotCase{Linearisation::Emission, Basis::Trilinear},
                                           DotCase{Linearisation::Emission, Basis::Box},
                                           DotCase{Linearisation::Albedo, Basis::Trilinear},
                                           DotCase{Linearisation::Albedo, Basis::Box},
                                           DotCase{Linearisation::Joint, Basis::Trilinear},
                                           DotCase{Linearisation::Joint, Basis::Box},
                                           DotCase{Linearisation::Extinction, Basis::Trilinear},
                                           DotCase{Linearisation::Extinction, Basis::Box}),
                         [](const auto& info) { return caseName(info.param.lin, info.param.basis); });

}  // namespace
}  // namespace volstyle::test
