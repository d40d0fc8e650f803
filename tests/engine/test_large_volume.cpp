// A sparse volume whose fields exceed one 128 MiB storage-buffer binding
// (lavapipe's maxStorageBufferRange) renders like the CPU twin.
#include "device_fixture.hpp"

#include "operators/cpu_twin.hpp"
#include "operators/device_scene.hpp"
#include "operators/ray_operator.hpp"
#include "volume/generate.hpp"

namespace volstyle::test {
namespace {

TEST_F(DeviceTest, VolumeLargerThanOneBindingRenders) {
  // 140 blobs of 64^3 voxels in a 1024^3 box: ~37M active voxels, and more slots.
  Medium m = scatteredBlobs(1024, 64, 140, 0.004, 21);
  m.setConstantAlbedo(glm::vec3(0.0f));
  m.setConstantEmission(glm::vec3(1.0f, 0.5f, 0.25f));
  const size_t sigmaBytes = m.grid.slotCount() * sizeof(float);
  const size_t limit = context().selected().maxStorageBufferRange;
  std::cout << "slots " << m.grid.slotCount() << ", sigma_t " << (sigmaBytes >> 20) << " MiB, emission "
            << (3 * sigmaBytes >> 20) << " MiB, binding limit " << (limit >> 20) << " MiB\n";
  ASSERT_GT(sigmaBytes, size_t(128) << 20) << "the test volume must exceed one 128 MiB binding";

  EnvironmentMap env = EnvironmentMap::constant(glm::vec3(0.0f));
  std::vector<Camera> cams = {Camera::lookAt({0, 0, 1400}, {0, 0, 0}, {0, 1, 0}, 45.0, 24, 24)};
  MarchSettings s{.stepsPerVoxel = 0.5};
  DeviceScene scene(context(), m, env);
  RayOperator op(scene, cams, s);
  vk::DeviceBuffer px(context(), op.residualSize() * 4, "px");
  op.render(px);
  auto ref = CpuTwin(m, env, cams, s).render();
  auto v = px.view<const float>();
  std::vector<double> dev(v.begin(), v.end());
  double lit = 0;
  for (size_t i = 0; i < ref.size(); i += 4) lit += ref[i];
  double err = relativeRms(ref, dev);
  std::cout << "large volume: relative RMS device vs twin " << err << ", summed red " << lit << "\n";
  EXPECT_GT(lit, 0.1) << "the camera must see the blobs";
  EXPECT_LE(err, 1e-4);
}

}  // namespace
}  // namespace volstyle::test
