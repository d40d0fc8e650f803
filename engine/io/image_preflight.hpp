// Checks of an image file's structure against its size, made before
// OpenImageIO reads it: where a corrupt file would make a third-party reader
// allocate far more than the file holds, or leak, volstyle refuses it first
// with an InputError that names the file and says what is wrong (found by
// tests/fuzz/fuzz_image.cpp; see tests/fuzz/known_issues/README.md).
#pragma once

#include <filesystem>

namespace volstyle {

// PNG: whole chunks up to IEND. OpenEXR: every header attribute within the
// file. Other formats, and files that are not PNG/EXR by signature: nothing.
void preflightImageFile(const std::filesystem::path& file);

}  // namespace volstyle
