#pragma once
// `--base`, the option every command that reads a job spec shares: where the
// spec's relative paths resolve (jobs/spec/spec.hpp ParseOptions::base).
#include <string>

#include <CLI/CLI.hpp>

namespace volstyle::cli {

inline CLI::Option* addBaseOption(CLI::App* cmd, std::string& base) {
  return cmd->add_option("--base", base,
                         "Base directory for relative paths in the spec (default: the current directory). "
                         "Paths never resolve against the spec file's own location.");
}

}  // namespace volstyle::cli
