// phd_fit --jobs / --shard: three jobs (the first with a malformed keypoint file) as two
// shards; the good ones finish, the broken one's status names the file and the problem and
// does not stop the job after it; a rerun redoes only the unfinished job, and once its input
// is fixed it finishes too. The jobs run as child processes of this test binary
// (tests/main.cpp: --as-phd-fit).
#include <catch2/catch.hpp>

#include <string>
#include <vector>

#include "nn/io/io.h"
#include "nn/io/json.h"
#include "tools/app/jobs_app.h"

using namespace app;

namespace {

const std::string kRoot = "build/test_jobs";
const std::string kDemo = "examples/demo/subject_00";

// A folder of two demo frames; broken: the second a camera file, not keypoints (a file cut
// short would be one frame with nobody, not a failed job).
std::string frames(const std::string& name, bool broken) {
  const std::string d = kRoot + "/" + name;
  nn::make_dirs(d);
  nn::write_file_atomic(d + "/000000.json", nn::read_file(kDemo + "/frames/000000.json"));
  nn::write_file_atomic(d + "/000001.json",
                        broken ? std::string("{\"width\": 960, \"height\": 540}") : nn::read_file(kDemo + "/frames/000001.json"));
  return d;
}

std::string job_line(const std::string& kp, const std::string& out) {
  return "keypoints=" + kp + " camera=" + kDemo + "/camera.json calibration=" + kDemo + "/calibration.json subject=" + kDemo +
         "/subject.json out=" + kRoot + "/" + out;
}

JobsOptions shard(int i) {
  JobsOptions o;
  o.file = kRoot + "/jobs.txt";
  o.shard = i;
  o.shards = 2;
  o.common = {"--iterations", "2", "--no-images"};
  o.command = {"/proc/self/exe", "--as-phd-fit"};
  o.quiet = true;
  return o;
}

json::Value status(const std::string& out) { return json::Value::parse(nn::read_file(kRoot + "/" + out + ".status.json")); }

}  // namespace

TEST_CASE("phd_fit --jobs: a broken job fails alone, with its problem named; a rerun redoes only it", "[app][jobs]") {
  nn::make_dirs(kRoot);
  for (const char* f : {"a", "b", "c"}) {
    std::remove((kRoot + "/" + f + ".status.json").c_str());
    std::remove((kRoot + "/" + f + "/results.json").c_str());
  }
  const std::string bad = frames("bad_frames", true), good = frames("good_frames", false);
  nn::write_file_atomic(kRoot + "/jobs.txt",
                        "# three videos\n" + job_line(bad, "a") + "\n\n" + job_line(good, "b") + "\n" + job_line(good, "c") + "\n");
  // Shard 0/2: jobs 0 (broken) and 2; shard 1/2: job 1.
  const std::vector<JobOutcome> s0 = run_jobs(shard(0)), s1 = run_jobs(shard(1));
  REQUIRE(s0.size() == 2);
  REQUIRE(s1.size() == 1);
  CHECK(s0[0].index == 0);
  CHECK(s0[0].state == "failed");
  CHECK(s0[1].index == 2);
  CHECK(s0[1].state == "done");
  CHECK(s1[0].index == 1);
  CHECK(s1[0].state == "done");
  const json::Value a = status("a");
  CHECK(a.at("state").as_string() == "failed");
  CHECK(a.at("exit_code").as_number() == 1);
  CHECK(a.at("line").as_number() == 2);
  const std::string msg = a.at("message").as_string();
  INFO(msg);
  CHECK(msg.find("000001.json") != std::string::npos);
  CHECK(msg.find("not a keypoint file") != std::string::npos);
  CHECK(status("b").at("state").as_string() == "done");
  CHECK(status("c").at("seconds").as_number() > 0);
  CHECK(nn::file_exists(kRoot + "/c/results.json"));
  CHECK(nn::file_exists(kRoot + "/c.log"));

  // The rerun: only the failed job runs again.
  const std::string b_status = nn::read_file(kRoot + "/b.status.json");
  const std::vector<JobOutcome> r0 = run_jobs(shard(0)), r1 = run_jobs(shard(1));
  REQUIRE(r0.size() == 2);
  CHECK(r0[0].state == "failed");
  CHECK(r0[1].state == "skipped");
  CHECK(r1[0].state == "skipped");
  CHECK(nn::read_file(kRoot + "/b.status.json") == b_status);

  // Fixed, it finishes; the others are still not redone.
  frames("bad_frames", false);
  const std::vector<JobOutcome> f0 = run_jobs(shard(0));
  CHECK(f0[0].state == "done");
  CHECK(f0[1].state == "skipped");
  CHECK(status("a").at("state").as_string() == "done");
  CHECK(nn::file_exists(kRoot + "/a/results.json"));
}

TEST_CASE("phd_fit --jobs: a bad jobs file is refused with the file, the line and the problem", "[app][jobs]") {
  nn::make_dirs(kRoot);
  struct Row {
    std::string text, says;
  };
  const std::vector<Row> rows = {
      {"keypoints=k camera=c.json\n", "jobs_bad.txt:1: the job has no out="},
      {"# only a comment\n\n", "no jobs"},
      {"camera=c.json out=o\n", "jobs_bad.txt:1: the job has no keypoints="},
      {"keypoints=k out=o\nkeypoints=k2 out=o/\n", "jobs_bad.txt:2: out=o is also the output of line 1"},
      {"keypoints=k --out o\n", "jobs_bad.txt:1: \"--out\" is not key=value"},
      {"keypoints=\"k out=o\n", "jobs_bad.txt:1: a double quote is not closed"},
      {"keypoints=k out=\n", "jobs_bad.txt:1: out= has no value"},
      {"keypoints=k out=o bvh=o.log\n", "jobs_bad.txt:1: bvh=o.log is the job's .log file"},
      {"keypoints=k out=o/ gltf=./o.status.json\n", "jobs_bad.txt:1: gltf=./o.status.json is the job's .status.json file"},
      // One folder however spelled, or one inside the other (each job replaces its whole folder).
      {"keypoints=k out=fits/a\nkeypoints=k out=./fits//a\n", "jobs_bad.txt:2: out=./fits//a is also the output of line 1"},
      {"keypoints=k out=fits/a\nkeypoints=k out=fits/a/b\n", "jobs_bad.txt:2: out=fits/a/b lies inside the output of line 1"},
      {"keypoints=k out=fits/a/b\n\nkeypoints=k out=fits/a\n", "jobs_bad.txt:3: out=fits/a holds the output of line 1"},
      // A NUL ended the program's argument: out=o\0x wrote the job's log and status over o.
      {std::string("keypoints=k out=o\0x\n", 20), "jobs_bad.txt:1: holds a NUL byte"},
  };
  for (const Row& r : rows) {
    nn::write_file_atomic(kRoot + "/jobs_bad.txt", r.text);
    INFO(r.text);
    CHECK_THROWS_WITH(read_jobs(kRoot + "/jobs_bad.txt"), Catch::Contains(r.says));
  }
  nn::write_file_atomic(kRoot + "/jobs_ok.txt", "keypoints=\"a b\" strict out=o1\n");
  const std::vector<JobLine> j = read_jobs(kRoot + "/jobs_ok.txt");
  REQUIRE(j.size() == 1);
  CHECK(j[0].args == std::vector<std::string>{"--keypoints", "a b", "--strict", "--out", "o1"});
  // A trailing comment (a '#' starting a word) is no option; a '#' inside a word or quotes is
  // kept; a UTF-8 byte-order mark is no part of the first key.
  nn::write_file_atomic(kRoot + "/jobs_comments.txt",
                        "\xEF\xBB\xBFkeypoints=k out=o1 # the first video\n"
                        "  # an indented comment\n"
                        "keypoints=k#2 camera=\"c #1.json\" out=o2\t#tab then comment strict\n");
  const std::vector<JobLine> c = read_jobs(kRoot + "/jobs_comments.txt");
  REQUIRE(c.size() == 2);
  CHECK(c[0].args == std::vector<std::string>{"--keypoints", "k", "--out", "o1"});
  CHECK(c[1].args == std::vector<std::string>{"--keypoints", "k#2", "--camera", "c #1.json", "--out", "o2"});
  CHECK(c[1].line == 3);
  CHECK(jobs_main({"--jobs", kRoot + "/jobs_ok.txt", "--shard", "2/2"}) == 2);
  CHECK(jobs_main({"--jobs", kRoot + "/jobs_ok.txt", "--out", "x"}) == 2);
  CHECK(jobs_main({"--shard", "0/2"}) == 2);
  CHECK(jobs_main({"--jobs=" + kRoot + "/jobs_ok.txt", "--shard=0/0"}) == 2);
  CHECK(is_jobs_run({"--shard=1/2"}));
  CHECK_FALSE(is_jobs_run({"--keypoints", "k"}));
  CHECK(jobs_main({"--jobs", kRoot + "/no_such_jobs.txt"}) == 1);
}

TEST_CASE("phd_fit --jobs: a job that crashes or cannot start is a failed job, not a failed shard", "[app][jobs]") {
  nn::make_dirs(kRoot);
  nn::write_file_atomic(kRoot + "/jobs_crash.txt", "keypoints=k out=" + kRoot + "/crash\nkeypoints=k out=" + kRoot + "/crash2\n");
  std::remove((kRoot + "/crash.status.json").c_str());
  JobsOptions o;
  o.file = kRoot + "/jobs_crash.txt";
  o.quiet = true;
  o.command = {"/bin/sh", "-c", "echo about to crash >&2; kill -SEGV $$", "sh"};
  const std::vector<JobOutcome> r = run_jobs(o);
  REQUIRE(r.size() == 2);
  CHECK(r[0].state == "failed");
  CHECK(r[0].exit_code == 128 + 11);
  CHECK_THAT(r[0].message, Catch::Contains("killed by signal 11") && Catch::Contains("about to crash"));
  CHECK(r[1].state == "failed");
  o.command = {"/no/such/program"};
  const std::vector<JobOutcome> n = run_jobs(o);
  CHECK(n[0].exit_code == 127);
  CHECK_THAT(n[0].message, Catch::Contains("cannot run /no/such/program"));
  o.command = {"/bin/true"};  // exit 0 without results
  CHECK_THAT(run_jobs(o)[0].message, Catch::Contains("wrote no " + kRoot + "/crash/results.json"));
}
