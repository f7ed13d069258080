// tools/app/cli.h — command-line options for the programs: "--name value" and "--switch",
// declared with their help text and default, so that --help documents every one and
// an unknown option is an error naming it.
#pragma once

#include <functional>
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
  // Numbers are parsed strictly by nn::parse_number / nn::parse_integer (nn/io/parse.h):
  // the whole value, finite, an integer whole and within [lo, hi]; anything else is a
  // UsageError naming the option and the problem ("--iterations: 4294967296 is above the
  // largest allowed value, 1000000"). Without a range: any finite number, any int.
  double num(const std::string& name, double lo, double hi) const;
  double num(const std::string& name) const;
  // A person's height in metres, [0.5, 2.6]; a value that reads as centimetres (50-260) is
  // refused with the value in metres to give instead.
  double height_m(const std::string& name) const;
  long integer(const std::string& name, long lo, long hi) const;
  long integer(const std::string& name) const;
  // An output file or folder: the value, which must not be empty (a UsageError: "--out ''"
  // would otherwise write to the root folder).
  std::string output_path(const std::string& name) const;
  // An input file or folder: the value as given, else the default (a shipped file) found by
  // nn::resource_path, so that the program runs from any working directory.
  std::string input_path(const std::string& name) const;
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

// path made absolute (against the working folder) and normalised: empty and "." parts
// dropped, ".." taking back the part before it, no trailing '/', and the longest prefix that
// exists with its symbolic links resolved; so two spellings of one output ("out/a.bvh",
// "./out//x/../a.bvh") compare equal, and a program can refuse outputs that would overwrite
// each other before any work.
std::string normal_path(const std::string& path);
// True when path is folder or lies inside it (both normalised).
bool path_within(const std::string& path, const std::string& folder);

// How the programs end on an exception: a UsageError is bad usage (status 2, its message
// followed by usage_hint unless it points at --help already), any other exception a failure
// (status 1, its message).
struct Failure {
  int code;
  std::string message;
};
// The Failure of the exception being handled: call it inside a catch block.
Failure current_failure(const std::string& usage_hint = "");
// Prints "program: message" on stderr; returns the status.
int report(const std::string& program, const Failure& f);
// A program's main: body's status, or an escaping exception reported as above.
int run_main(const std::string& program, const std::function<int()>& body, const std::string& usage_hint = "");

// A program made of subcommands ("phd_body make ..."): runs the one named by argv[1]
// (each gets the whole argv; its options start at argv[2]). Prints the usage for
// none, --help or an unknown name; turns a UsageError into exit status 2 and any other
// exception into a one-line message and status 1, both naming program and command.
using Command = int (*)(int argc, char** argv);
int run_commands(const std::string& program, const std::vector<std::pair<std::string, Command>>& commands, int argc, char** argv);

}  // namespace app
