// tools/app/cli.h — command-line options for the programs: "--name value" and "--switch",
// declared with their help text and default, so that --help documents every one and
// an unknown option is an error naming it.
#pragma once

#include <map>
#include <stdexcept>
#include <string>
#include <utility>
#include <vector>

#include "nn/io/io.h"

namespace app {

using nn::number_text;

struct UsageError : std::runtime_error {
  using std::runtime_error::runtime_error;
};

class Cli {
 public:
  Cli(std::string program, std::string summary) : program_(std::move(program)), summary_(std::move(summary)) {}
  // An option taking a value; default_value "" means none.
  Cli& option(const std::string& name, const std::string& default_value, const std::string& help);
  Cli& flag(const std::string& name, const std::string& help);  // a switch, off by default
  // Parses argv[first..argc); positional arguments are kept in order. Throws UsageError.
  void parse(int argc, char** argv, int first = 1);
  bool help_requested() const { return help_; }
  // parse(), then print the help on stdout if it was asked for: returns true when the
  // program should stop there (exit 0).
  bool parse_or_help(int argc, char** argv, int first = 1);
  std::string help() const;

  bool has(const std::string& name) const;  // given on the command line (or a flag set)
  std::string str(const std::string& name) const;
  double num(const std::string& name) const;   // throws UsageError if not a number
  long integer(const std::string& name) const;  // throws UsageError if not an integer
  bool on(const std::string& name) const { return has(name); }
  const std::vector<std::string>& positional() const { return positional_; }

 private:
  struct Opt {
    std::string name, default_value, help;
    bool is_flag;
  };
  std::string program_, summary_;
  std::vector<Opt> opts_;
  std::map<std::string, std::string> given_;
  std::vector<std::string> positional_;
  bool help_ = false;
  const Opt* find(const std::string& name) const;
};

// A program made of subcommands ("phd_body make ..."): runs the one named by argv[1]
// (each gets the whole argv; its options start at argv[2]). Prints the usage for
// none, --help or an unknown name; turns a UsageError into exit status 2 and any other
// exception into a one-line message and status 1, both naming program and command.
using Command = int (*)(int argc, char** argv);
int run_commands(const std::string& program, const std::vector<std::pair<std::string, Command>>& commands, int argc, char** argv);

}  // namespace app
