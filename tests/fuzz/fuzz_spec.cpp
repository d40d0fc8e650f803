// Fuzz target: the job spec parser and validator (jobs/spec/spec.hpp).
// Contract checked for every input:
//  * parseJobText never throws and never crashes, whatever the bytes;
//  * a spec is returned iff the report has no error; the exit code is 0, 2 or 3
//    and agrees with ok();
//  * every diagnostic names the display file and formats to one line;
//  * an accepted spec's resolved JSON (toJson) validates again and parses back
//    to an equal JobSpec (what `submit` relies on: the spool stores toJson).
#include "fuzz_support.hpp"
#include "jobs/spec/spec.hpp"

#include <string>
#include <string_view>

using namespace volstyle;
using namespace volstyle::jobs;

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  const std::string_view text(reinterpret_cast<const char*>(data), size);
  ParseOptions po;
  po.base = "/nonexistent/volstyle-fuzz-base";  // relative paths resolve here; nothing is read
  po.checkFiles = false;                        // let specs naming files reach the semantic layer
  const ParseResult r = parseJobText(text, "fuzz.json", po);

  if (r.spec.has_value() != r.report.ok()) fuzz::violated("spec returned iff report.ok() does not hold");
  const int code = r.report.exitCode();
  if (code != 0 && code != 2 && code != 3) fuzz::violated("exit code " + std::to_string(code) + " not in {0,2,3}");
  if ((code == 0) != r.report.ok()) fuzz::violated("exit code 0 iff ok does not hold");
  for (const Diagnostic& d : r.report.diagnostics) {
    const std::string line = d.format();
    if (line.find('\n') != std::string::npos) fuzz::violated("diagnostic spans lines: " + line);
    if (line.rfind("fuzz.json", 0) != 0) fuzz::violated("diagnostic does not name the file: " + line);
  }
  (void)r.report.toJson().dump();

  if (r.spec) {
    const nlohmann::json resolved = toJson(*r.spec);
    const ParseResult again = parseJobText(resolved.dump(), "resolved.json", po);
    if (!again.spec) fuzz::violated("resolved spec does not validate: " + again.report.format() + "\n" + resolved.dump());
    if (!(*again.spec == *r.spec)) fuzz::violated("resolved spec parses back to a different JobSpec: " + resolved.dump());
  }
  return 0;
}
