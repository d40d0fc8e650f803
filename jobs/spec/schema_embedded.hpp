#pragma once
// The JSON schemas, embedded at build time from jobs/schema/*.json by
// jobs/cmake/embed_text.cmake (so the binary validates without the source tree).

namespace volstyle::jobs::embedded {
extern const unsigned char kJobSchemaJson[];
extern const unsigned char kResultSchemaJson[];
}  // namespace volstyle::jobs::embedded
