#pragma once
#include <string>
namespace volstyle {
// "volstyle <version>" as recorded in outputs and manifests.
std::string softwareVersion();
}  // namespace volstyle
