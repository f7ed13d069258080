// tools/app/jobs_app.h — many videos: `phd_fit --jobs FILE [--shard I/N] [options for every job]`.
//
// The jobs file has one job (one video) per line: whitespace-separated phd_fit options written
// key=value (a switch as its bare name; a value with spaces in double quotes), keypoints= and
// out= required (each job's out= a folder of its own: not another job's however spelled, nor
// inside or around one), e.g.
//     keypoints=vids/a/kp camera=vids/a/camera.json calibration=vids/a/rest.json height=1.80 out=fits/a
//     keypoints=vids/b/kp focal=1450 width=1920 height-px=1080 shape=people/b.json strict out=fits/b
// A '#' starting a word (at the line's start or after a blank, outside quotes) begins a comment
// to the end of the line; blank lines are skipped, and a UTF-8 byte-order mark at the file's start
// is ignored. Jobs are numbered 0, 1, ... in file order (comment lines not counted), and
// --shard I/N runs the jobs whose number is I modulo N (for
// a Slurm array: --shard $SLURM_ARRAY_TASK_ID/$SLURM_ARRAY_TASK_COUNT). Paths are as on the
// command line (relative to the working folder). Options given beside --jobs go to every job,
// before the job's own (so a job's own value wins: phd_fit keeps an option's last value).
//
// Each job runs as a child process (the same program with the job's options), one after the
// other, so that a crash of one cannot stop the others. Beside the job's output folder OUT:
// OUT.log (the child's stdout and stderr) and OUT.status.json, written atomically:
//     {"job": 3, "line": 5, "state": "running" | "done" | "failed", "exit_code": 1,
//      "message": "the child's last stderr line (names the file and the problem)",
//      "started": "2026-12-15T07:30:00Z", "seconds": 12.5, "args": [...], "log": "OUT.log"}
// A job whose status is done, with the same args, and whose OUT/results.json exists is
// skipped: rerunning a shard redoes only what is unfinished (failed, interrupted, never run,
// or changed). The shard's exit status is 0 when every one of its jobs is done, else 1.
#pragma once

#include <string>
#include <vector>

namespace app {

struct JobLine {
  int index = 0, line = 0;        // the job's number and its line in the file (1-based)
  std::vector<std::string> args;  // the job's phd_fit options ("--key", "value", ...)
  std::string out;                // its output folder
};

// The jobs of a file; throws nn::IoError naming the file, the line and the problem.
std::vector<JobLine> read_jobs(const std::string& path);

struct JobsOptions {
  std::string file;
  int shard = 0, shards = 1;
  std::vector<std::string> common;  // options for every job, before its own
  // How a job is run: the program and its leading arguments (the tests run themselves as
  // phd_fit this way).
  std::vector<std::string> command = {"/proc/self/exe"};
  bool quiet = false;  // no line per job on stdout
};

struct JobOutcome {
  int index = 0;
  std::string state;  // "done", "failed" or "skipped" (done before)
  int exit_code = 0;
  std::string message;
};

// Runs the shard's jobs (see above); the outcome of each, in job order.
std::vector<JobOutcome> run_jobs(const JobsOptions& opt);

// True when args (without the program name) ask for a jobs run (--jobs or --shard).
bool is_jobs_run(const std::vector<std::string>& args);
// phd_fit --jobs: the options read, the shard run, a summary line; the exit status (2: bad
// usage, 1: a bad jobs file or a failed job, 0: every job of the shard done).
int jobs_main(const std::vector<std::string>& args);

}  // namespace app
