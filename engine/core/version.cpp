#include "core/version.hpp"
namespace volstyle {
std::string softwareVersion() { return std::string("volstyle ") + VOLSTYLE_VERSION; }
}  // namespace volstyle
