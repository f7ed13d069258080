// make bench (summary, the default) — the performance table of the project in one place:
// each figure measured with 2 threads and with 1 (speed-up beside it), against PyTorch on
// the same PointDiT configuration where /usr/bin/python3 has torch, and against the GEMM
// limit of this machine measured in the same run (a large matmul, ours and Eigen's).
//
//   PointDiT denoising step (batch 1, 32) and forward+backward at the training batch (32)
//   point fitter fits/s (batch 1, 64); SHAPify ms per calibration frame
//   fitting: ms per frame at batch 1, frames/s over a 64-frame sequence in batches of 32,
//   with the split between PointDiT, point fitter, body model, losses, backward, optimiser
//   ./phd_fit on the demo with its defaults (frames/s) and its peak memory (/usr/bin/time -v), where both exist
//
// Every figure is a median over repeated runs (bench::median_seconds); nothing here is an
// assertion, only measurements.
#include <sys/stat.h>

#include <Eigen/Core>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <string>
#include <vector>

#include "bench.h"
#include "bench_inputs.h"
#include "nn/kernels.h"
#include "nn/ops.h"
#include "nn/parallel.h"
#include "nn/rng.h"
#include "nn/simd_avx2.h"
#include "phd/data/synth.h"
#include "phd/fit/fit.h"
#include "phd/fit/point_fitter.h"
#include "phd/fit/shapify.h"
#include "phd/model/pointdit.h"
#include "phd/model/prior.h"
#include "phd/train/motion_data.h"

namespace {

struct Row {
  std::string name, unit;
  double t2 = 0, t1 = 0;       // the figure with 2 threads and with 1
  bool higher_better = false;  // fits/s, frames/s, GFLOP/s
  std::string note;
};

std::vector<Row> rows;

// Runs measure() (returning the figure) with 2 threads, then with 1.
void row(const std::string& name, const std::string& unit, bool higher_better, const std::function<double()>& measure,
         const std::string& note = "") {
  Row r;
  r.name = name;
  r.unit = unit;
  r.higher_better = higher_better;
  r.note = note;
  nn::set_threads(2);
  r.t2 = measure();
  nn::set_threads(1);
  r.t1 = measure();
  nn::set_threads(2);
  rows.push_back(r);
  std::fprintf(stderr, "  %-52s %10.3f %s (2 threads)\n", name.c_str(), r.t2, unit.c_str());
}

bool file_exists(const char* p) {
  struct stat st;
  return stat(p, &st) == 0;
}

std::string run_command(const std::string& cmd) {
  std::string out;
  FILE* f = popen(cmd.c_str(), "r");
  if (!f) return out;
  char buf[4096];
  size_t n;
  while ((n = std::fread(buf, 1, sizeof buf, f)) > 0) out.append(buf, n);
  pclose(f);
  return out;
}

// The "<label>   <value> ms" figure of a line of the torch script's output, or -1.
double torch_ms(const std::string& text, const std::string& label) {
  const size_t at = text.find(label);
  if (at == std::string::npos) return -1;
  double v = -1;
  return std::sscanf(text.c_str() + at + label.size(), " %lf ms", &v) == 1 ? v : -1;
}

}  // namespace

void bench::run_summary() {
  rows.clear();
  std::fprintf(stderr, "bench summary: measuring (each figure with 2 threads, then 1) ...\n");

  // GEMM limit: a large square product, ours (the AVX2 path where the CPU has it) and Eigen's.
  const int G = 1024;
  std::vector<float> A(size_t(G) * G), B(A.size()), C(A.size());
  nn::Rng rng(1);
  for (float& v : A) v = float(rng.uniform() - 0.5);
  for (float& v : B) v = float(rng.uniform() - 0.5);
  const double gflop = 2.0 * G * G * G * 1e-9;
  row(
      "GEMM limit: 1024^3 matmul, ours (nn::gemm)", "GFLOP/s", true,
      [&] {
        return gflop /
               bench::median_seconds([&] { nn::gemm<float>(false, false, G, G, G, 1.f, A.data(), G, B.data(), G, 0.f, C.data(), G); }, 3);
      },
      nn::avx2::wide_available() ? "AVX2/FMA path, 512-bit kernels"
      : nn::avx2::available()    ? "AVX2/FMA path"
                                 : "Eigen path (no AVX2/FMA)");
  row("GEMM limit: 1024^3 matmul, Eigen (one thread per tile)", "GFLOP/s", true, [&] {
    Eigen::Map<const Eigen::MatrixXf> a(A.data(), G, G), b(B.data(), G, G);
    Eigen::Map<Eigen::MatrixXf> c(C.data(), G, G);
    // Eigen's own product, column blocks spread over the threads (EIGEN_DONT_PARALLELIZE).
    const int nb = 8, w = G / nb;
    return gflop / bench::median_seconds(
                       [&] { nn::parallel_for(nb, [&](int64_t j) { c.middleCols(j * w, w).noalias() = a * b.middleCols(j * w, w); }); }, 3);
  });
  const double limit2 = std::max(rows[0].t2, rows[1].t2), limit1 = std::max(rows[0].t1, rows[1].t1);

  // PointDiT at the shipped weights' configuration (random weights).
  const phd::PointDiTConfig cfg = bench::shipped_config();
  phd::PointDiT net(cfg);
  net.init(rng);
  for (int64_t i = 0; i < net.params().size(); ++i) net.params().values()[i] = float(0.02 * rng.normal());
  nn::Tape<float> tp;
  double step_flops[2] = {0, 0};
  const int batches[2] = {1, 32};
  for (int bi = 0; bi < 2; ++bi) {
    const int N = batches[bi];
    const bench::PointDiTInputs v = bench::make_pointdit_inputs(cfg, N, rng);
    tp.reset();
    net.forward(tp, bench::bind(tp, cfg, N, v));
    for (const auto& n : tp.nodes()) step_flops[bi] += n.flops;
    row(
        "PointDiT denoising step, batch " + std::to_string(N), "ms", false,
        [&] {
          return 1e3 * bench::median_seconds(
                           [&] {
                             tp.reset();
                             nn::NoGrad<float> ng(tp);
                             net.forward(tp, bench::bind(tp, cfg, N, v));
                           },
                           5);
        },
        N == 32 ? "one call of 32" : "");
    if (N == 32) {
      // As the prior runs it (phd/model/prior.cpp): chunks of 8 frames.
      bench::PointDiTInputs c8[4];
      for (int c = 0; c < 4; ++c) c8[c] = bench::make_pointdit_inputs(cfg, 8, rng);
      row(
          "PointDiT denoising step, batch 32 in chunks of 8", "ms", false,
          [&] {
            return 1e3 * bench::median_seconds(
                             [&] {
                               for (int c = 0; c < 4; ++c) {
                                 tp.reset();
                                 nn::NoGrad<float> ng(tp);
                                 net.forward(tp, bench::bind(tp, cfg, 8, c8[c]));
                               }
                             },
                             5);
          },
          "as the prior runs it");
    }
  }
  const bench::PointDiTInputs tv = bench::make_pointdit_inputs(cfg, 32, rng);
  double train_flops = 0;
  row("PointDiT forward+backward, batch 32", "ms", false, [&] {
    return 1e3 * bench::median_seconds(
                     [&] {
                       tp.reset();
                       net.params().zero_grad();
                       const nn::Tensor<float> out = net.forward(tp, bench::bind(tp, cfg, 32, tv));
                       const nn::Tensor<float> loss = nn::mean_all(tp, nn::square(tp, out));
                       train_flops = 0;
                       for (const auto& n : tp.nodes()) train_flops += n.flops;
                       tp.backward(loss);
                     },
                     3, 1.0);
  });
  train_flops *= 3;  // backward counted as twice the forward
  if (bench::train_step_seconds(2, 1) > 0)
    row(
        "phd_train, batch 32 in 2 micro-batches", "samples/s", true, [&] { return 32 / bench::train_step_seconds(2, 5); },
        "the whole step: synthesis, forward, backward, optimiser");

  // PyTorch on the same configuration and threads.
  double torch_ms_[2][3];
  bool have_torch = false;
  for (auto& a : torch_ms_)
    for (double& v : a) v = -1;
  if (file_exists("/usr/bin/python3") && file_exists("tools/scripts/bench_pointdit_torch.py")) {
    std::fprintf(stderr, "  PyTorch (tools/scripts/bench_pointdit_torch.py) ...\n");
    // Each figure the better of two runs of the script (PyTorch's timings vary from run to
    // run here more than ours: its thread pools), so that the comparison is fair to it.
    for (int t = 0; t < 2; ++t) {
      for (int rep = 0; rep < 2; ++rep) {
        const std::string th = std::to_string(2 - t);
        const std::string out = run_command("OMP_NUM_THREADS=" + th + " OPENBLAS_NUM_THREADS=" + th +
                                            " /usr/bin/python3 tools/scripts/bench_pointdit_torch.py --width " + std::to_string(cfg.width) +
                                            " --depth " + std::to_string(cfg.depth) + " --heads " + std::to_string(cfg.heads) +
                                            " --shape-dims " + std::to_string(cfg.shape_dims) + " --threads " + th + " 2>&1");
        const char* labels[3] = {"denoising step, batch 1", "denoising step, batch 32", "forward+backward, batch 32"};
        for (int i = 0; i < 3; ++i) {
          const double v = torch_ms(out, labels[i]);
          if (v > 0 && (torch_ms_[t][i] < 0 || v < torch_ms_[t][i])) torch_ms_[t][i] = v;
        }
        if (torch_ms_[t][0] < 0) {
          std::fprintf(stderr, "  PyTorch skipped: %s\n", out.substr(0, out.find('\n')).c_str());
          break;
        }
      }
      if (torch_ms_[t][0] > 0) have_torch = true;
      if (!have_torch) break;
    }
  } else {
    std::fprintf(stderr, "  PyTorch skipped: no /usr/bin/python3 or tools/scripts/bench_pointdit_torch.py\n");
  }

  // Point fitter and SHAPify on exact points / keypoints of validation poses.
  const smpl::BodyModel model = smpl::BodyModel::load("weights/body/phd_neutral.npz");
  const bench::ValidationViews views = bench::validation_views(model);
  const std::vector<double>& beta = views.beta;
  const std::vector<phd::Observation>& obs = views.obs;
  const std::vector<float>& targets = views.points;
  const phd::PointFitter fitter(model);
  for (int n : {1, 64})
    row("point fitter, batch " + std::to_string(n), "fits/s", true,
        [&] { return n / bench::median_seconds([&] { fitter.fit_batch(n, targets.data(), nullptr, {phd::PointFitOptions{}}); }, 5); });
  const phd::ShapifyInput sin = bench::calibration_input(model, beta);
  const phd::Shapifier shapifier(model);
  row("SHAPify, one calibration frame", "ms", false, [&] { return 1e3 * bench::median_seconds([&] { shapifier.run(sin); }, 3); });

  // Fitting with the shipped prior and default settings, 64 frames of the validation poses.
  double fit_flops_per_frame = 0;
  phd::FitTiming split;
  if (file_exists("weights/pointdit.safetensors")) {
    const phd::PointPrior prior = phd::PointPrior::load("weights/pointdit.safetensors");
    std::vector<phd::FrameInput> in(obs.size());
    for (size_t i = 0; i < obs.size(); ++i) {
      std::copy(obs[i].coco, obs[i].coco + 51, in[i].coco);
      in[i].K = obs[i].K;
    }
    std::vector<double> fb(beta.begin(), beta.begin() + 10);
    phd::FitOptions one;
    one.batch = 1;
    const phd::Fitter f1(model, &prior, fb, one);
    const std::vector<phd::FrameInput> four(in.begin(), in.begin() + 4);
    row("fit, batch 1 (4 frames)", "ms/frame", false, [&] { return 1e3 / 4 * bench::median_seconds([&] { f1.fit(four); }, 3, 0.0); });
    const phd::Fitter f32(model, &prior, fb, phd::FitOptions{});
    row("fit, 64 frames in batches of 32", "frames/s", true, [&] {
      phd::FitTiming t;
      const double s = bench::median_seconds([&] { f32.fit(in, &t); }, 3, 0.0);
      if (nn::max_threads() == 2) split = t;
      return 64 / s;
    });
    // Per sample and step the network's cost is the batch-32 step's over 32; a call carries a row per frame and hypothesis.
    fit_flops_per_frame = split.frames > 0 ? double(split.network_rows) / split.frames * step_flops[1] / 32 : 0;
  } else {
    std::fprintf(stderr, "  fitting skipped: no weights/pointdit.safetensors\n");
  }

  // The product on the demo with its defaults (a video: per-frame fits, then the sequence
  // stage): frames/s from the fitting time phd_fit reports itself (after loading and
  // SHAPify), the median of 3 runs after one that checks it works. demo_fps: one run's
  // frames/s, or -1 when phd_fit did not say how many frames it fitted in how long.
  auto demo_fps = [] {
    const std::string out =
        run_command("OMP_NUM_THREADS=" + std::to_string(nn::max_threads()) + " ./phd_fit --out build/bench-fit --no-images 2>/dev/null");
    int ok = 0;
    size_t all = 0;
    double s = 0;
    const size_t hit = out.find(" frames fitted in ");
    const size_t at = hit == std::string::npos ? hit : out.rfind("phd_fit: ", hit);
    if (at == std::string::npos || std::sscanf(out.c_str() + at, "phd_fit: %d of %zu frames fitted in %lf s", &ok, &all, &s) != 3 || s <= 0)
      return -1.0;
    return ok / s;
  };
  if (!file_exists("phd_fit") || !file_exists("examples/demo") || demo_fps() < 0) {
    std::fprintf(stderr, "  ./phd_fit on the demo skipped: no ./phd_fit or examples/demo, or the run failed\n");
  } else {
    row("./phd_fit on the demo (its default: per-frame fits + the sequence stage)", "frames/s", true, [&] {
      std::vector<double> fps;
      for (int rep = 0; rep < 3; ++rep) fps.push_back(demo_fps());
      std::sort(fps.begin(), fps.end());
      return fps[1];
    });
  }

  // Peak memory of the product on the demo.
  double peak_mb = -1;
  if (file_exists("/usr/bin/time") && file_exists("phd_fit") && file_exists("examples/demo")) {
    std::fprintf(stderr, "  ./phd_fit peak memory (/usr/bin/time -v) ...\n");
    const std::string d = "examples/demo/subject_00";
    const std::string out = run_command("OMP_NUM_THREADS=2 /usr/bin/time -v ./phd_fit --keypoints " + d + "/frames --camera " + d +
                                        "/camera.json --calibration " + d + "/calibration.json --subject " + d +
                                        "/subject.json --out build/bench-fit --no-images 2>&1");
    const size_t at = out.find("Maximum resident set size (kbytes):");
    if (at != std::string::npos && out.find("frames fitted") != std::string::npos) peak_mb = std::atof(out.c_str() + at + 36) / 1024;
  }

  // The table.
  std::printf("\n## make bench: PHD performance on this machine (%s)\n\n", nn::avx2::wide_available()
                                                                               ? "AVX2/FMA kernels, 512-bit where AVX-512F"
                                                                           : nn::avx2::available() ? "AVX2/FMA kernels"
                                                                                                   : "portable kernels");
  std::printf("| figure | 2 threads | 1 thread | speed-up 1->2 | PyTorch (2 thr) | PyTorch / ours |\n|---|---|---|---|---|---|\n");
  auto torch_for = [&](const Row& r, double& t) {
    for (int i = 0; i < 3; ++i) {
      static const char* names[3] = {"PointDiT denoising step, batch 1", "PointDiT denoising step, batch 32",
                                     "PointDiT forward+backward, batch 32"};
      if (r.name.rfind(names[i], 0) == 0 && have_torch && torch_ms_[0][i] > 0) {
        t = torch_ms_[0][i];
        return true;
      }
    }
    return false;
  };
  for (const Row& r : rows) {
    const double su = r.higher_better ? r.t2 / r.t1 : r.t1 / r.t2;
    std::printf("| %s | %.3g %s | %.3g %s | %.2fx |", r.name.c_str(), r.t2, r.unit.c_str(), r.t1, r.unit.c_str(), su);
    double t = 0;
    if (torch_for(r, t))
      std::printf(" %.3g ms | %.2fx |", t, t / r.t2);
    else
      std::printf(" | |");
    if (!r.note.empty()) std::printf(" %s", r.note.c_str());
    std::printf("\n");
  }
  std::printf("\nPointDiT FLOPs (counted by the tape): %.1f MFLOP per sample per step, %.1f MFLOP per training sample (fwd+bwd).\n",
              step_flops[0] * 1e-6, train_flops / 32 * 1e-6);
  std::printf("GEMM limit: %.1f GFLOP/s with 2 threads, %.1f with 1 (the better of the two matmuls above).\n", limit2, limit1);
  for (const Row& r : rows) {
    int bi = r.name == "PointDiT denoising step, batch 1" ? 0 : r.name.rfind("PointDiT denoising step, batch 32", 0) == 0 ? 1 : -1;
    if (bi >= 0)
      std::printf("%s: %.1f GFLOP/s = %.0f %% of the GEMM limit (2 threads); %.1f GFLOP/s = %.0f %% (1 thread).\n", r.name.c_str(),
                  step_flops[bi] / (r.t2 * 1e-3) * 1e-9, 100 * step_flops[bi] / (r.t2 * 1e-3) * 1e-9 / limit2,
                  step_flops[bi] / (r.t1 * 1e-3) * 1e-9, 100 * step_flops[bi] / (r.t1 * 1e-3) * 1e-9 / limit1);
    if (r.name == "PointDiT forward+backward, batch 32")
      std::printf("%s: %.1f GFLOP/s (2 threads), %.0f samples/s.\n", r.name.c_str(), train_flops / (r.t2 * 1e-3) * 1e-9,
                  32 / (r.t2 * 1e-3));
  }
  if (split.total > 0) {
    const double T = split.total;
    std::printf(
        "Fitting split (64 frames, 2 threads, %.2f s): PointDiT %.0f %% (%d batched calls), point fitter %.0f %%, body model %.0f %%, "
        "losses %.0f %%, backward %.0f %%, optimiser %.0f %%, other %.0f %%.\n",
        T, 100 * split.network / T, split.network_calls, 100 * split.point_fitter / T, 100 * split.body_model / T, 100 * split.losses / T,
        100 * split.backward / T, 100 * split.optimiser / T,
        100 * (T - split.network - split.point_fitter - split.body_model - split.losses - split.backward - split.optimiser) / T);
    std::printf(
        "Network bound: %.0f MFLOP of PointDiT per fitted frame; at the GEMM limit (%.1f GFLOP/s) that alone allows %.0f frames/s.\n",
        fit_flops_per_frame * 1e-6, limit2, limit2 * 1e9 / fit_flops_per_frame);
  }
  if (peak_mb > 0)
    std::printf("./phd_fit on the demo: peak resident memory %.0f MB (/usr/bin/time -v, 2 threads).\n", peak_mb);
  else
    std::printf("./phd_fit peak memory: not measured (needs /usr/bin/time, ./phd_fit and examples/demo).\n");
}
