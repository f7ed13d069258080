#include "nn/cli.h"

#include <cerrno>
#include <cmath>
#include <cstdlib>

namespace nn {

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

std::string Cli::help() const {
  std::string s = "usage: " + program_ + " [options]\n" + summary_ + "\n\noptions:\n";
  for (const Opt& o : opts_) {
    std::string left = "  --" + o.name + (o.is_flag ? "" : " VALUE");
    if (left.size() < 28) left.append(28 - left.size(), ' ');
    else left += "\n" + std::string(28, ' ');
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

double Cli::num(const std::string& name) const {
  const std::string s = str(name);
  char* end = nullptr;
  errno = 0;
  const double v = std::strtod(s.c_str(), &end);
  if (s.empty() || *end != 0 || errno != 0 || !std::isfinite(v)) throw UsageError("--" + name + ": \"" + s + "\" is not a number");
  return v;
}

long Cli::integer(const std::string& name) const {
  const std::string s = str(name);
  char* end = nullptr;
  errno = 0;
  const long v = std::strtol(s.c_str(), &end, 10);
  if (s.empty() || *end != 0 || errno != 0) throw UsageError("--" + name + ": \"" + s + "\" is not an integer");
  return v;
}

}  // namespace nn
