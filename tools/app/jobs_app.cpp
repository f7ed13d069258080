// tools/app/jobs_app.cpp — phd_fit --jobs: the jobs file, the shard's jobs run one by one as
// child processes, their status files (tools/app/jobs_app.h).
#include "tools/app/jobs_app.h"

#include <fcntl.h>
#include <spawn.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <chrono>
#include <csignal>
#include <cstdio>
#include <cstring>
#include <ctime>
#include <map>

#include "nn/io/io.h"
#include "nn/io/json.h"
#include "nn/io/parse.h"
#include "tools/app/cli.h"

extern char** environ;

namespace app {

namespace {

// One line's tokens: split at blanks outside double quotes, the quotes removed; a '#' that
// starts a token (at the line's start or after a blank, outside quotes) begins a comment
// running to the end of the line ("out=fits/a  # the first video"), while one inside a
// token or quotes is kept (out=take#2).
std::vector<std::string> tokens_of(const std::string& line, const std::string& where) {
  std::vector<std::string> out;
  std::string cur;
  bool quoted = false, any = false;
  for (char c : line) {
    // A program's argument ends at a NUL: the job's out= would name another folder, its log
    // and status written over it.
    if (c == '\0') throw nn::IoError(where + ": holds a NUL byte (a binary file, or a text saved as UTF-16?)");
    if (c == '#' && !quoted && !any) break;
    if (c == '"') {
      quoted = !quoted;
      any = true;
    } else if (!quoted && (c == ' ' || c == '\t' || c == '\r')) {
      if (any) out.push_back(cur);
      cur.clear();
      any = false;
    } else {
      cur += c;
      any = true;
    }
  }
  if (quoted) throw nn::IoError(where + ": a double quote is not closed");
  if (any) out.push_back(cur);
  return out;
}

JobLine job_of(const std::vector<std::string>& tokens, const std::string& where) {
  JobLine j;
  bool has_keypoints = false;
  for (const std::string& t : tokens) {
    const size_t eq = t.find('=');
    const std::string key = t.substr(0, eq);
    if (key.empty() || key[0] == '-')
      throw nn::IoError(where + ": \"" + t + "\" is not key=value or a switch name (write keypoints=DIR, not --keypoints DIR)");
    if (key == "jobs" || key == "shard") throw nn::IoError(where + ": " + key + "= cannot be a job's option");
    j.args.push_back("--" + key);
    if (eq == std::string::npos) continue;
    const std::string value = t.substr(eq + 1);
    if (value.empty()) throw nn::IoError(where + ": " + key + "= has no value");
    j.args.push_back(value);
    if (key == "out") j.out = value;
    if (key == "keypoints") has_keypoints = true;
  }
  if (!has_keypoints) throw nn::IoError(where + ": the job has no keypoints=");
  while (j.out.size() > 1 && j.out.back() == '/') j.out.pop_back();
  if (j.out.empty()) throw nn::IoError(where + ": the job has no out= (its output folder)");
  // The runner writes OUT.log and OUT.status.json beside the folder: no animation over them.
  for (size_t i = 0; i + 1 < j.args.size(); ++i)
    if (j.args[i] == "--bvh" || j.args[i] == "--gltf" || j.args[i] == "--npz")
      for (const std::string& mine : {j.out + ".log", j.out + ".status.json"})
        if (normal_path(j.args[i + 1]) == normal_path(mine))
          throw nn::IoError(where + ": " + j.args[i].substr(2) + "=" + j.args[i + 1] + " is the job's " + mine.substr(j.out.size()) +
                            " file, which the runner writes");
  return j;
}

std::string status_path(const JobLine& j) { return j.out + ".status.json"; }
std::string log_path(const JobLine& j) { return j.out + ".log"; }

std::string utc_now() {
  const std::time_t t = std::time(nullptr);
  std::tm tm{};
  gmtime_r(&t, &tm);
  char b[32];
  std::strftime(b, sizeof b, "%Y-%m-%dT%H:%M:%SZ", &tm);
  return b;
}

json::Value args_json(const std::vector<std::string>& args) { return json::Value::array(args.begin(), args.end()); }

// Done before: a done status with the same args, and the results in place.
bool done_before(const JobLine& j, const std::vector<std::string>& args) {
  if (!nn::file_exists(status_path(j)) || !nn::file_exists(j.out + "/results.json")) return false;
  try {
    const json::Value s = json::Value::parse(nn::read_file(status_path(j)), status_path(j));
    const json::Value* state = s.find("state");
    const json::Value* a = s.find("args");
    return state && state->is_string() && state->as_string() == "done" && a && a->dump() == args_json(args).dump();
  } catch (const std::exception&) {
    return false;  // an unreadable status: the job is redone
  }
}

struct ChildResult {
  int code = 0;
  std::string message;
};

// Keeps the last non-empty line of a stream read in pieces (lines end at '\n' or '\r').
struct LastLine {
  std::string cur, last;
  void add(const char* p, size_t n) {
    for (size_t i = 0; i < n; ++i) {
      if (p[i] == '\n' || p[i] == '\r') {
        if (cur.find_first_not_of(" \t") != std::string::npos) last = cur;
        cur.clear();
      } else {
        cur += p[i];
      }
    }
  }
  std::string get() const { return cur.find_first_not_of(" \t") != std::string::npos ? cur : last; }
};

std::string errno_text(int e) { return std::strerror(e); }

// Runs argv with stdout into the log and stderr through a pipe (copied into the log, its last
// line kept); waits for it.
ChildResult run_child(const std::vector<std::string>& argv, const std::string& log) {
  const int logfd = ::open(log.c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_APPEND | O_CLOEXEC, 0644);
  if (logfd < 0) return {1, log + ": cannot be written: " + errno_text(errno)};
  int pfd[2];
  if (::pipe2(pfd, O_CLOEXEC) != 0) {
    ::close(logfd);
    return {1, "cannot make a pipe: " + errno_text(errno)};
  }
  posix_spawn_file_actions_t fa;
  posix_spawn_file_actions_init(&fa);
  posix_spawn_file_actions_adddup2(&fa, logfd, 1);
  posix_spawn_file_actions_adddup2(&fa, pfd[1], 2);
  std::vector<char*> cargv;
  for (const std::string& a : argv) cargv.push_back(const_cast<char*>(a.c_str()));
  cargv.push_back(nullptr);
  pid_t pid = 0;
  const int rc = posix_spawn(&pid, argv[0].c_str(), &fa, nullptr, cargv.data(), environ);
  posix_spawn_file_actions_destroy(&fa);
  ::close(pfd[1]);
  LastLine last;
  if (rc == 0) {
    char buf[4096];
    for (;;) {
      const ssize_t n = ::read(pfd[0], buf, sizeof buf);
      if (n < 0 && errno == EINTR) continue;
      if (n <= 0) break;
      last.add(buf, size_t(n));
      if (::write(logfd, buf, size_t(n)) < 0) break;
    }
  }
  ::close(pfd[0]);
  ::close(logfd);
  if (rc != 0) return {127, "cannot run " + argv[0] + ": " + errno_text(rc)};
  int status = 0;
  while (::waitpid(pid, &status, 0) < 0)
    if (errno != EINTR) return {1, "waitpid: " + errno_text(errno)};
  ChildResult r;
  const std::string line = last.get();
  if (WIFSIGNALED(status)) {
    r.code = 128 + WTERMSIG(status);
    r.message = "killed by signal " + std::to_string(WTERMSIG(status)) + " (" + strsignal(WTERMSIG(status)) + ")" +
                (line.empty() ? "" : "; its last line: " + line);
  } else {
    r.code = WEXITSTATUS(status);
    if (r.code != 0) r.message = line.empty() ? "exit status " + std::to_string(r.code) + ", nothing on stderr (see " + log + ")" : line;
  }
  return r;
}

void write_status(const JobLine& j, const std::vector<std::string>& args, const std::string& state, int code, const std::string& message,
                  const std::string& started, double seconds) {
  json::Value s = json::Value::object();
  s.set("job", j.index);
  s.set("line", j.line);
  s.set("state", state);
  s.set("exit_code", code);
  s.set("message", message);
  s.set("started", started);
  s.set("seconds", seconds);
  s.set("out", j.out);
  s.set("log", log_path(j));
  s.set("args", args_json(args));
  nn::write_file_atomic(status_path(j), s.dump(1) + "\n");
}

JobOutcome run_one(const JobsOptions& opt, const JobLine& j) {
  std::vector<std::string> args = opt.common;
  args.insert(args.end(), j.args.begin(), j.args.end());
  JobOutcome o;
  o.index = j.index;
  if (done_before(j, args)) {
    o.state = "skipped";
    return o;
  }
  nn::make_parent_dirs(j.out);
  const std::string started = utc_now();
  write_status(j, args, "running", 0, "", started, 0);
  std::vector<std::string> argv = opt.command;
  argv.insert(argv.end(), args.begin(), args.end());
  const auto t0 = std::chrono::steady_clock::now();
  ChildResult r = run_child(argv, log_path(j));
  const double seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  if (r.code == 0 && !nn::file_exists(j.out + "/results.json")) {
    r.code = 1;
    r.message = "exited with status 0 but wrote no " + j.out + "/results.json (see " + log_path(j) + ")";
  }
  o.state = r.code == 0 ? "done" : "failed";
  o.exit_code = r.code;
  o.message = r.message;
  write_status(j, args, o.state, r.code, r.message, started, seconds);
  return o;
}

const char* kJobsHelp =
    "phd_fit --jobs FILE [--shard I/N] [phd_fit options for every job]\n"
    "\n"
    "Fits many videos, one per line of FILE, each as its own phd_fit process, one after the other:\n"
    "  keypoints=vids/a/kp camera=vids/a/camera.json calibration=vids/a/rest.json height=1.80 out=fits/a\n"
    "  keypoints=vids/b/kp focal=1450 width=1920 height-px=1080 shape=people/b.json strict out=fits/b\n"
    "A line holds phd_fit's options as key=value (a switch: its name alone; a value with spaces in double\n"
    "quotes); keypoints= and out= are required; a # starting a word begins a comment to the end of the line,\n"
    "and blank lines are skipped. Options given beside --jobs go to every job, before its own (a job's\n"
    "own wins). Jobs are\n"
    "numbered 0, 1, ... in file order; --shard I/N (default 0/1) runs those whose number is I modulo N\n"
    "(Slurm: --shard $SLURM_ARRAY_TASK_ID/$SLURM_ARRAY_TASK_COUNT). Each job writes OUT.log and\n"
    "OUT.status.json (state done / failed, exit code, the message naming the problem, timings) beside its\n"
    "folder OUT; a failed job never stops the others, and a job done before (same options, OUT/results.json\n"
    "present) is skipped, so a rerun redoes only what is unfinished. Exit status 0 when every job of the\n"
    "shard is done, 1 otherwise, 2 for bad usage.\n";

JobsOptions parse_jobs_args(const std::vector<std::string>& args, bool* help) {
  JobsOptions o;
  bool has_shard = false;
  for (size_t i = 0; i < args.size(); ++i) {
    const std::string a = args[i].substr(0, args[i].find('='));  // --name=value as phd_fit takes it too
    const bool inline_value = a.size() < args[i].size();
    if (a == "--help" || a == "-h") {
      *help = true;
      return o;
    }
    if (a == "--jobs" || a == "--shard") {
      if (!inline_value && i + 1 >= args.size()) throw UsageError(a + " needs a value");
      const std::string v = inline_value ? args[i].substr(a.size() + 1) : args[++i];
      if (a == "--jobs") {
        o.file = v;
        continue;
      }
      has_shard = true;
      const size_t slash = v.find('/');
      if (slash == std::string::npos) throw UsageError("--shard " + v + ": expected I/N (e.g. 0/4)");
      try {
        o.shards = int(nn::parse_integer(v.substr(slash + 1), 1, 1000000, "--shard N"));
        o.shard = int(nn::parse_integer(v.substr(0, slash), 0, o.shards - 1, "--shard I"));
      } catch (const std::invalid_argument& e) {
        throw UsageError(std::string(e.what()) + " (--shard " + v + ": I in [0, N))");
      }
      continue;
    }
    if (a == "--out" || a == "--keypoints") throw UsageError(a + " is given per job in the jobs file (" + a.substr(2) + "=...)");
    o.common.push_back(a);
  }
  if (o.file.empty()) throw UsageError(has_shard ? "--shard needs --jobs FILE" : "--jobs needs a file");
  return o;
}

// Throws unless out (normalised) is neither another job's output, however spelled, nor
// inside one or around one (each job replaces its whole folder: a nested one is lost, or
// stops the other's rerun); outs maps the outputs so far to their lines.
void check_own_folder(std::map<std::string, int>& outs, const JobLine& j, const std::string& where) {
  const std::string p = normal_path(j.out);
  const auto other = [&](int line) { return " the output of line " + std::to_string(line) + " (each job needs a folder of its own)"; };
  if (outs.count(p)) throw nn::IoError(where + ": out=" + j.out + " is also" + other(outs[p]));
  for (std::string up = p; up.rfind('/') != std::string::npos && up.size() > 1;) {
    up = up.substr(0, std::max<size_t>(up.rfind('/'), 1));
    if (outs.count(up)) throw nn::IoError(where + ": out=" + j.out + " lies inside" + other(outs[up]));
  }
  const auto in = outs.lower_bound(p + "/");
  if (in != outs.end() && in->first.compare(0, p.size() + 1, p + "/") == 0)
    throw nn::IoError(where + ": out=" + j.out + " holds" + other(in->second));
  outs.emplace(p, j.line);
}

}  // namespace

std::vector<JobLine> read_jobs(const std::string& path) {
  std::string text = nn::read_file(path);
  if (text.compare(0, 3, "\xEF\xBB\xBF") == 0) text.erase(0, 3);  // a UTF-8 byte-order mark, as Windows editors save
  std::vector<JobLine> jobs;
  std::map<std::string, int> out_line;
  size_t at = 0;
  for (int line = 1; at <= text.size(); ++line) {
    size_t end = text.find('\n', at);
    if (end == std::string::npos) end = text.size();
    const std::string where = path + ":" + std::to_string(line);
    const std::vector<std::string> tokens = tokens_of(text.substr(at, end - at), where);
    at = end + 1;
    if (tokens.empty()) continue;  // blank, or only a comment
    JobLine j = job_of(tokens, where);
    j.index = int(jobs.size());
    j.line = line;
    check_own_folder(out_line, j, where);
    jobs.push_back(j);
  }
  if (jobs.empty()) throw nn::IoError(path + ": no jobs (one line per video: keypoints=DIR ... out=DIR)");
  return jobs;
}

std::vector<JobOutcome> run_jobs(const JobsOptions& opt) {
  const std::vector<JobLine> jobs = read_jobs(opt.file);
  std::vector<JobOutcome> out;
  for (const JobLine& j : jobs) {
    if (j.index % opt.shards != opt.shard) continue;
    out.push_back(run_one(opt, j));
    const JobOutcome& o = out.back();
    if (opt.quiet) continue;
    std::printf("phd_fit: job %d (%s:%d) -> %s: %s", j.index, opt.file.c_str(), j.line, j.out.c_str(),
                o.state == "skipped" ? "done before, skipped" : o.state.c_str());
    if (o.state == "failed") std::printf(" (exit %d): %s; log %s", o.exit_code, o.message.c_str(), log_path(j).c_str());
    std::printf("\n");
    std::fflush(stdout);
  }
  return out;
}

bool is_jobs_run(const std::vector<std::string>& args) {
  for (const std::string& a : args) {
    const std::string name = a.substr(0, a.find('='));
    if (name == "--jobs" || name == "--shard") return true;
  }
  return false;
}

int jobs_main(const std::vector<std::string>& args) {
  return run_main(
      "phd_fit",
      [&] {
        bool help = false;
        const JobsOptions opt = parse_jobs_args(args, &help);
        if (help) {
          std::fputs(kJobsHelp, stdout);
          return 0;
        }
        const std::vector<JobOutcome> outcomes = run_jobs(opt);
        int done = 0, skipped = 0, failed = 0;
        for (const JobOutcome& o : outcomes) (o.state == "done" ? done : o.state == "skipped" ? skipped : failed)++;
        std::printf("phd_fit: shard %d/%d of %s: %zu jobs: %d done, %d done before (skipped), %d failed\n", opt.shard, opt.shards,
                    opt.file.c_str(), outcomes.size(), done, skipped, failed);
        return failed == 0 ? 0 : 1;
      },
      " (see phd_fit --jobs FILE --help)");
}

}  // namespace app
