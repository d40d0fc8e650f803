// The device-selection policy (vk/device_selection.hpp) over fake device lists
// (two NVIDIA GPUs + lavapipe), and one real selection on this machine's
// lavapipe that shows the fallback log line.
#include <gtest/gtest.h>

#include <spdlog/sinks/ostream_sink.h>
#include <spdlog/spdlog.h>

#include <cstdlib>
#include <sstream>

#include "vk/context.hpp"
#include "vk/device_selection.hpp"

namespace volstyle::vk {
namespace {

constexpr const char* kUuidA = "8932f937-d72c-4106-c12f-20bd9faed9f6";  // PCI 0000:41:00.0
constexpr const char* kUuidB = "499943e5-f155-f631-f44c-a61ca5995fd2";  // PCI 0000:01:00.0

DeviceReport fake(uint32_t index, std::string name, std::string type, std::string uuid, uint32_t vendor,
                  std::string pci) {
  DeviceReport d;
  d.index = index;
  d.name = std::move(name);
  d.type = std::move(type);
  d.uuid = std::move(uuid);
  d.vendorId = vendor;
  d.pciBusId = std::move(pci);
  d.usable = true;
  return d;
}

// Vulkan enumerates the GPU on the higher PCI bus first, so Vulkan index and
// CUDA (PCI-order) index differ: CUDA 0 = Vulkan [1], CUDA 1 = Vulkan [0].
std::vector<DeviceReport> twoH100sAndLavapipe() {
  return {fake(0, "NVIDIA H100 80GB HBM3", "discrete", kUuidA, kVendorNvidia, "0000:41:00.0"),
          fake(1, "NVIDIA H100 80GB HBM3", "discrete", kUuidB, kVendorNvidia, "0000:01:00.0"),
          fake(2, "llvmpipe (LLVM 15.0.6, 256 bits)", "cpu", "6d657361-3232-2e33-2e36-000000000000", 0x10005, "")};
}

SelectionRequest withCuda(std::optional<std::string> visible, bool allowCpu = true) {
  SelectionRequest r;
  r.allowCpu = allowCpu;
  r.farm.cudaVisibleDevices = std::move(visible);
  return r;
}

bool contains(const std::string& s, const std::string& part) { return s.find(part) != std::string::npos; }

TEST(DeviceSelection, AutoWithoutAssignmentTakesTheFirstDiscreteGpu) {
  const auto c = chooseDevice(twoH100sAndLavapipe(), SelectionRequest{});
  ASSERT_TRUE(c.ok()) << c.failure;
  EXPECT_EQ(*c.index, 0u);
  EXPECT_FALSE(c.cpuFallback);
  EXPECT_TRUE(contains(c.reason, "auto")) << c.reason;
}

TEST(DeviceSelection, CudaIndicesCountNvidiaDevicesInPciOrder) {
  auto c = chooseDevice(twoH100sAndLavapipe(), withCuda("0"));
  ASSERT_TRUE(c.ok()) << c.failure;
  EXPECT_EQ(*c.index, 1u);  // 0000:01:00.0
  EXPECT_TRUE(contains(c.reason, "CUDA_VISIBLE_DEVICES=\"0\"")) << c.reason;
  c = chooseDevice(twoH100sAndLavapipe(), withCuda("1"));
  ASSERT_TRUE(c.ok()) << c.failure;
  EXPECT_EQ(*c.index, 0u);  // 0000:41:00.0
  EXPECT_TRUE(c.notes.empty());  // identical GPUs: CUDA's default order agrees
}

TEST(DeviceSelection, CudaUuidsMatchVulkanDeviceUuids) {
  auto c = chooseDevice(twoH100sAndLavapipe(), withCuda(std::string("GPU-") + kUuidB));
  ASSERT_TRUE(c.ok()) << c.failure;
  EXPECT_EQ(*c.index, 1u);
  c = chooseDevice(twoH100sAndLavapipe(), withCuda("GPU-8932F937"));  // a unique prefix, any case
  ASSERT_TRUE(c.ok()) << c.failure;
  EXPECT_EQ(*c.index, 0u);
  c = chooseDevice(twoH100sAndLavapipe(), withCuda(std::string(" GPU-") + kUuidA + " , 0"));  // first entry wins
  ASSERT_TRUE(c.ok()) << c.failure;
  EXPECT_EQ(*c.index, 0u);
}

TEST(DeviceSelection, EmptyCudaVisibleDevicesMeansNoGpu) {
  auto c = chooseDevice(twoH100sAndLavapipe(), withCuda(""));
  ASSERT_TRUE(c.ok()) << c.failure;
  EXPECT_EQ(*c.index, 2u);
  EXPECT_TRUE(c.cpuFallback);
  EXPECT_TRUE(contains(c.reason, "gives this task no GPU")) << c.reason;
  EXPECT_TRUE(contains(c.reason, "falling back to the CPU device [2] llvmpipe")) << c.reason;

  c = chooseDevice(twoH100sAndLavapipe(), withCuda("", false));
  EXPECT_FALSE(c.ok());
  EXPECT_TRUE(contains(c.failure, "CPU fallback is not allowed")) << c.failure;
  for (const char* part : {"[0] NVIDIA H100", "[1] NVIDIA H100", "[2] llvmpipe", "CPU devices are not allowed"})
    EXPECT_TRUE(contains(c.failure, part)) << part << " not in " << c.failure;
}

TEST(DeviceSelection, MigInstancesCannotRunVulkan) {
  for (const std::string& mig :
       std::vector<std::string>{"MIG-1f292bf8-f63f-570f-a866-efaab3ceb50a", std::string("MIG-GPU-") + kUuidA + "/1/0"}) {
    auto c = chooseDevice(twoH100sAndLavapipe(), withCuda(mig, false));
    EXPECT_FALSE(c.ok()) << mig;
    EXPECT_TRUE(contains(c.failure, "MIG instance")) << c.failure;
    c = chooseDevice(twoH100sAndLavapipe(), withCuda(mig, true));
    ASSERT_TRUE(c.ok());
    EXPECT_TRUE(c.cpuFallback);
  }
}

TEST(DeviceSelection, AnInvalidEntryHidesItAndEverythingAfterIt) {
  auto c = chooseDevice(twoH100sAndLavapipe(), withCuda("foo,0"));
  ASSERT_TRUE(c.ok());
  EXPECT_TRUE(c.cpuFallback);  // nothing before "foo": no GPU, as CUDA would see it
  ASSERT_EQ(c.notes.size(), 1u);
  EXPECT_TRUE(contains(c.notes[0], "\"foo\" is not an index")) << c.notes[0];
  c = chooseDevice(twoH100sAndLavapipe(), withCuda("1,-1,0"));
  ASSERT_TRUE(c.ok());
  EXPECT_EQ(*c.index, 0u);
}

TEST(DeviceSelection, UnusableOrMissingAssignedGpusAreSkippedWithANote) {
  auto devices = twoH100sAndLavapipe();
  devices[1].usable = false;
  devices[1].rejectReasons = {"shaderBufferFloat32AtomicAdd not supported"};
  auto c = chooseDevice(devices, withCuda("0,1"));  // CUDA 0 = Vulkan [1], unusable
  ASSERT_TRUE(c.ok()) << c.failure;
  EXPECT_EQ(*c.index, 0u);
  ASSERT_EQ(c.notes.size(), 1u);
  EXPECT_TRUE(contains(c.notes[0], "skipped 0: [1] NVIDIA H100")) << c.notes[0];

  c = chooseDevice(twoH100sAndLavapipe(), withCuda("5", false));
  EXPECT_FALSE(c.ok());
  EXPECT_TRUE(contains(c.failure, "5: no NVIDIA Vulkan device with that index (2 NVIDIA device(s) found)")) << c.failure;
  c = chooseDevice(twoH100sAndLavapipe(), withCuda("GPU-00000000-0000-0000-0000-000000000000", false));
  EXPECT_TRUE(contains(c.failure, "no Vulkan device has that UUID")) << c.failure;
}

TEST(DeviceSelection, ExplicitSelectorBeatsTheFarmAssignment) {
  SelectionRequest r = withCuda("0");
  r.selector = std::string("GPU-") + kUuidA;
  r.selectorOrigin = "--device";
  auto c = chooseDevice(twoH100sAndLavapipe(), r);
  ASSERT_TRUE(c.ok()) << c.failure;
  EXPECT_EQ(*c.index, 0u);
  ASSERT_EQ(c.notes.size(), 1u);
  EXPECT_TRUE(contains(c.notes[0], "ignoring the farm assignment CUDA_VISIBLE_DEVICES=\"0\"")) << c.notes[0];
  EXPECT_TRUE(contains(c.reason, "selected by --device")) << c.reason;

  r.selector = "1";  // an explicit index is Vulkan's, as `volstyle devices` lists it
  c = chooseDevice(twoH100sAndLavapipe(), r);
  ASSERT_TRUE(c.ok());
  EXPECT_EQ(*c.index, 1u);
  r.selector = kUuidB;  // bare UUID
  c = chooseDevice(twoH100sAndLavapipe(), r);
  ASSERT_TRUE(c.ok());
  EXPECT_EQ(*c.index, 1u);
}

TEST(DeviceSelection, ExplicitSelectorWithoutMatchFallsBackOnlyWhenAllowed) {
  SelectionRequest r;
  r.selector = "RTX 6000";
  r.selectorOrigin = "job device";
  auto c = chooseDevice(twoH100sAndLavapipe(), r);
  ASSERT_TRUE(c.ok());
  EXPECT_TRUE(c.cpuFallback);
  EXPECT_TRUE(contains(c.reason, "no device matches job device 'RTX 6000' (by name)")) << c.reason;
  r.allowCpu = false;
  c = chooseDevice(twoH100sAndLavapipe(), r);
  EXPECT_FALSE(c.ok());
  EXPECT_TRUE(contains(c.failure, "no device matches job device 'RTX 6000'")) << c.failure;
  // Asking for the CPU device by name is not a fallback: allowed either way.
  r.selector = "llvmpipe";
  c = chooseDevice(twoH100sAndLavapipe(), r);
  ASSERT_TRUE(c.ok()) << c.failure;
  EXPECT_EQ(*c.index, 2u);
  EXPECT_FALSE(c.cpuFallback);
}

TEST(DeviceSelection, AmbiguousUuidPrefixIsNotGuessed) {
  auto devices = twoH100sAndLavapipe();
  devices[1].uuid = "8932f937-0000-4106-c12f-20bd9faed9f6";
  SelectionRequest r;
  r.selector = "GPU-8932f937";
  r.allowCpu = false;
  auto c = chooseDevice(devices, r);
  EXPECT_FALSE(c.ok());
  EXPECT_TRUE(contains(c.failure, "ambiguous UUID prefix (2 devices match)")) << c.failure;
}

TEST(DeviceSelection, SlurmAndCondorAssignments) {
  SelectionRequest r;
  r.farm.slurmJobGpus = "0";
  r.farm.slurmStepGpus = "1";  // the step's GPUs are more specific than the job's
  auto c = chooseDevice(twoH100sAndLavapipe(), r);
  ASSERT_TRUE(c.ok()) << c.failure;
  EXPECT_EQ(*c.index, 0u);
  EXPECT_TRUE(contains(c.reason, "SLURM_STEP_GPUS=\"1\"")) << c.reason;
  r.farm.cudaVisibleDevices = "0";  // Slurm sets this too; it wins
  c = chooseDevice(twoH100sAndLavapipe(), r);
  EXPECT_EQ(*c.index, 1u);

  SelectionRequest condor;
  condor.farm.condorAssignedGpus = "CUDA1";
  c = chooseDevice(twoH100sAndLavapipe(), condor);
  ASSERT_TRUE(c.ok()) << c.failure;
  EXPECT_EQ(*c.index, 0u);
}

TEST(DeviceSelection, OrderCaveatsAreNoted) {
  auto devices = twoH100sAndLavapipe();
  devices[0].name = "NVIDIA RTX A6000";
  auto c = chooseDevice(devices, withCuda("0"));
  ASSERT_EQ(c.notes.size(), 1u);
  EXPECT_TRUE(contains(c.notes[0], "CUDA_DEVICE_ORDER is not PCI_BUS_ID")) << c.notes[0];
  SelectionRequest pciOrder = withCuda("0");
  pciOrder.farm.cudaDeviceOrder = "PCI_BUS_ID";
  EXPECT_TRUE(chooseDevice(devices, pciOrder).notes.empty());

  devices = twoH100sAndLavapipe();
  devices[0].pciBusId.clear();  // no VK_EXT_pci_bus_info: Vulkan's order
  c = chooseDevice(devices, withCuda("0"));
  EXPECT_EQ(*c.index, 0u);
  ASSERT_EQ(c.notes.size(), 1u);
  EXPECT_TRUE(contains(c.notes[0], "no PCI addresses")) << c.notes[0];
}

TEST(DeviceSelection, AutoOnACpuNodeNeedsPermission) {
  const std::vector<DeviceReport> cpuOnly{twoH100sAndLavapipe()[2]};
  std::vector<DeviceReport> devices = cpuOnly;
  devices[0].index = 0;
  SelectionRequest r;
  auto c = chooseDevice(devices, r);
  ASSERT_TRUE(c.ok());
  EXPECT_TRUE(c.cpuFallback);
  EXPECT_TRUE(contains(c.reason, "auto: no usable GPU; falling back")) << c.reason;
  r.allowCpu = false;
  c = chooseDevice(devices, r);
  EXPECT_FALSE(c.ok());
  EXPECT_TRUE(contains(c.failure, "[0] llvmpipe")) << c.failure;
  EXPECT_TRUE(chooseDevice({}, r).failure.find("no Vulkan devices found") != std::string::npos);
}

TEST(DeviceSelection, FarmAssignmentCanBeTurnedOff) {
  SelectionRequest r = withCuda("");
  r.useFarmAssignment = false;
  auto c = chooseDevice(twoH100sAndLavapipe(), r);
  ASSERT_TRUE(c.ok());
  EXPECT_EQ(*c.index, 0u);
  EXPECT_FALSE(c.cpuFallback);
}

TEST(DeviceSelection, EnvironmentIsDescribedForLogs) {
  FarmEnvironment e;
  e.cudaVisibleDevices = "";
  e.slurmJobGpus = "2,3";
  EXPECT_EQ(e.describe(), (std::vector<std::string>{"CUDA_VISIBLE_DEVICES=", "SLURM_JOB_GPUS=2,3"}));
}

// ----- this machine's devices (lavapipe on CI) -------------------------------------

class CapturedLog {
 public:
  CapturedLog() : previous_(spdlog::default_logger()) {
    auto sink = std::make_shared<spdlog::sinks::ostream_sink_mt>(out_);
    auto logger = std::make_shared<spdlog::logger>("captured", sink);
    logger->set_pattern("[%l] %v");
    logger->set_level(spdlog::level::info);
    spdlog::set_default_logger(logger);
  }
  ~CapturedLog() { spdlog::set_default_logger(previous_); }
  std::string text() const { return out_.str(); }

 private:
  std::shared_ptr<spdlog::logger> previous_;
  std::ostringstream out_;
};

TEST(DeviceSelectionOnThisMachine, ReportsCarryVendorAndPciAddress) {
  const auto devices = Context::listDevices();
  if (devices.empty()) GTEST_SKIP() << "no Vulkan devices on this machine";
  for (const auto& d : devices) {
    EXPECT_NE(d.vendorId, 0u) << d.name;
    if (!d.pciBusId.empty()) {
      EXPECT_EQ(d.pciBusId.size(), 12u) << d.pciBusId;  // dddd:bb:dd.f
    }
  }
}

TEST(DeviceSelectionOnThisMachine, EmptyCudaVisibleDevicesFallsBackToLavapipeAndSaysSo) {
  const auto devices = Context::listDevices();
  const bool hasCpu = std::any_of(devices.begin(), devices.end(), [](const DeviceReport& d) { return d.usable && d.type == "cpu"; });
  if (!hasCpu) GTEST_SKIP() << "no usable CPU Vulkan device (lavapipe) on this machine";
  ::setenv("CUDA_VISIBLE_DEVICES", "", 1);
  ::unsetenv("SLURM_STEP_GPUS");
  ::unsetenv("SLURM_JOB_GPUS");
  {
    CapturedLog log;
    Context ctx({.allowCpu = true, .validation = validationRequestedByEnvironment()});
    EXPECT_EQ(ctx.selected().type, "cpu");
    EXPECT_TRUE(contains(ctx.selectionReason(), "falling back to the CPU device")) << ctx.selectionReason();
    const std::string text = log.text();
    EXPECT_TRUE(contains(text, "[info] device selection: farm assignment CUDA_VISIBLE_DEVICES=\"\" gives this task no "
                               "GPU; falling back to the CPU device"))
        << text;
    std::cout << text;
  }
  try {
    Context ctx({.allowCpu = false, .validation = validationRequestedByEnvironment()});
    ADD_FAILURE() << "expected NoUsableDevice, got " << ctx.selected().name;
  } catch (const NoUsableDevice& e) {
    EXPECT_TRUE(contains(e.what(), "CPU fallback is not allowed")) << e.what();
    EXPECT_TRUE(contains(e.what(), "[0] ")) << e.what();
  }
  ::unsetenv("CUDA_VISIBLE_DEVICES");
}

}  // namespace
}  // namespace volstyle::vk
