// tools/app/cli.cpp — the option parser and the programs' shared handling of errors and subcommands.
#include "tools/app/cli.h"

#include <limits.h>
#include <stdlib.h>
#include <unistd.h>

#include <cfloat>
#include <climits>
#include <cstdio>
#include <memory>

#include "nn/io/parse.h"

namespace app {

Cli& Cli::option(const std::string& name, const std::string& default_value, const std::string& help) {
  opts_.push_back({name, default_value, help, false});
  return *this;
}

Cli& Cli::flag(const std::string& name, const std::string& help) {
  opts_.push_back({name, "", help, true});
  return *this;
}

const Cli::Opt* Cli::find(const std::string& name) const {
  for (const Opt& o : opts_)
    if (o.name == name) return &o;
  return nullptr;
}

void Cli::parse(int argc, char** argv, int first) {
  for (int i = first; i < argc; ++i) {
    std::string a = argv[i];
    if (a == "--help" || a == "-h") {
      help_ = true;
      continue;
    }
    if (a.rfind("--", 0) != 0) {
      positional_.push_back(a);
      continue;
    }
    std::string name = a.substr(2), value;
    const size_t eq = name.find('=');
    if (eq != std::string::npos) {
      value = name.substr(eq + 1);
      name = name.substr(0, eq);
    }
    const Opt* o = find(name);
    if (!o) throw UsageError("unknown option --" + name + " (see " + program_ + " --help)");
    if (o->is_flag) {
      if (eq != std::string::npos) throw UsageError("--" + name + " takes no value");
      given_[name] = "1";
      continue;
    }
    if (eq == std::string::npos) {
      if (i + 1 >= argc) throw UsageError("--" + name + " needs a value");
      value = argv[++i];
    }
    given_[name] = value;
  }
}

bool Cli::parse_or_help(int argc, char** argv, int first) {
  parse(argc, argv, first);
  if (help_) std::fputs(help().c_str(), stdout);
  return help_;
}

std::string Cli::help() const {
  std::string s = "usage: " + program_ + " [options]\n" + summary_ + "\n\noptions:\n";
  for (const Opt& o : opts_) {
    std::string left = "  --" + o.name + (o.is_flag ? "" : " VALUE");
    if (left.size() < 28)
      left.append(28 - left.size(), ' ');
    else
      left += "\n" + std::string(28, ' ');
    s += left + o.help;
    if (!o.is_flag && !o.default_value.empty()) s += " (default: " + o.default_value + ")";
    s += "\n";
  }
  s += "  --help                    this text\n";
  return s;
}

bool Cli::has(const std::string& name) const { return given_.count(name) > 0; }

std::string Cli::str(const std::string& name) const {
  auto it = given_.find(name);
  if (it != given_.end()) return it->second;
  const Opt* o = find(name);
  if (!o) throw std::logic_error("Cli: undeclared option --" + name);
  return o->default_value;
}

double Cli::num(const std::string& name, double lo, double hi) const {
  try {
    return nn::parse_number(str(name), lo, hi, "--" + name);
  } catch (const std::invalid_argument& e) {
    throw UsageError(e.what());
  }
}

double Cli::num(const std::string& name) const { return num(name, -DBL_MAX, DBL_MAX); }

double Cli::height_m(const std::string& name) const {
  const double v = num(name);
  if (v >= 50 && v <= 260) {
    char m[32];
    std::snprintf(m, sizeof m, "%.2f", v / 100);
    throw UsageError("--" + name + " " + str(name) + ": the height is in metres (" + str(name) + " cm is --" + name + " " + m + ")");
  }
  return num(name, 0.5, 2.6);
}

long Cli::integer(const std::string& name, long lo, long hi) const {
  try {
    return long(nn::parse_integer(str(name), lo, hi, "--" + name));
  } catch (const std::invalid_argument& e) {
    throw UsageError(e.what());
  }
}

// The callers store an int: a value that does not fit one is an error, never truncated.
long Cli::integer(const std::string& name) const { return integer(name, INT_MIN, INT_MAX); }

std::string Cli::output_path(const std::string& name) const {
  const std::string s = str(name);
  if (s.empty()) throw UsageError("--" + name + ": needs a path, got nothing");
  return s;
}

std::string Cli::input_path(const std::string& name) const { return has(name) ? str(name) : nn::resource_path(str(name)); }

std::string normal_path(const std::string& path) {
  std::string abs = path;
  if (abs.empty() || abs[0] != '/') {
    char cwd[PATH_MAX];
    abs = std::string(getcwd(cwd, sizeof cwd) ? cwd : ".") + "/" + abs;
  }
  std::vector<std::string> parts;
  size_t at = 0;
  while (at <= abs.size()) {
    size_t slash = abs.find('/', at);
    if (slash == std::string::npos) slash = abs.size();
    const std::string part = abs.substr(at, slash - at);
    at = slash + 1;
    if (part.empty() || part == ".") continue;
    if (part == "..") {
      if (!parts.empty()) parts.pop_back();
      continue;
    }
    parts.push_back(part);
  }
  // The longest prefix that exists, with its symbolic links resolved; the rest as written.
  for (size_t n = parts.size() + 1; n-- > 0;) {
    std::string prefix = "/";
    for (size_t i = 0; i < n; ++i) prefix += (i ? "/" : "") + parts[i];
    const std::unique_ptr<char, void (*)(void*)> real(realpath(prefix.c_str(), nullptr), free);
    if (!real) continue;
    std::string out = real.get();
    for (size_t i = n; i < parts.size(); ++i) out += (out.back() == '/' ? "" : "/") + parts[i];
    return out;
  }
  std::string out;
  for (const std::string& p : parts) out += "/" + p;
  return out.empty() ? "/" : out;
}

bool path_within(const std::string& path, const std::string& folder) {
  const std::string p = normal_path(path), f = normal_path(folder);
  const std::string prefix = f == "/" ? f : f + "/";
  return p == f || p.compare(0, prefix.size(), prefix) == 0;
}

Failure current_failure(const std::string& usage_hint) {
  try {
    throw;
  } catch (const UsageError& e) {
    // A message that points at --help already (Cli's "unknown option --x (see phd_fit
    // --help)") gets no second pointer.
    const std::string m = e.what();
    return {2, m.find(" --help)") != std::string::npos ? m : m + usage_hint};
  } catch (const std::exception& e) {
    return {1, e.what()};
  }
}

int report(const std::string& program, const Failure& f) {
  std::fprintf(stderr, "%s: %s\n", program.c_str(), f.message.c_str());
  return f.code;
}

int run_main(const std::string& program, const std::function<int()>& body, const std::string& usage_hint) {
  try {
    return body();
  } catch (const std::exception&) {
    return report(program, current_failure(usage_hint));
  }
}

int run_commands(const std::string& program, const std::vector<std::pair<std::string, Command>>& commands, int argc, char** argv) {
  std::string names;
  for (const auto& c : commands) names += (names.empty() ? "" : "|") + c.first;
  const std::string usage = "usage: " + program + " " + names + " [options]   (" + program + " COMMAND --help for each)\n";
  if (argc < 2 || std::string(argv[1]) == "--help" || std::string(argv[1]) == "-h") {
    std::fputs(usage.c_str(), argc < 2 ? stderr : stdout);
    return argc < 2 ? 2 : 0;
  }
  const std::string cmd = argv[1];
  for (const auto& c : commands)
    if (c.first == cmd) return run_main(program + " " + cmd, [&] { return c.second(argc, argv); });
  std::fprintf(stderr, "%s: unknown command \"%s\"\n%s", program.c_str(), cmd.c_str(), usage.c_str());
  return 2;
}

}  // namespace app
