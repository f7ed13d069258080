// make bench (sequence) — video fitting over a 64-frame sequence of consecutive validation
// poses seen by one fixed camera: the per-frame fits (default settings, batches of 32), the
// sequence stage alone on them (phd/fit/sequence.h), and both together (frames/s); then the
// same from previous-frame starts (chains side by side, phd_fit --previous-init).
#include <cstdio>
#include <vector>

#include "bench.h"
#include "nn/io/io.h"
#include "nn/parallel.h"
#include "nn/rng.h"
#include "phd/data/synth.h"
#include "phd/fit/sequence.h"
#include "phd/train/motion_data.h"

void bench::run_sequence() {
  std::printf("\nsequence: %d OpenMP thread(s); median over 3 runs, 64 frames\n", nn::max_threads());
  if (!nn::file_exists("weights/pointdit.safetensors")) {
    std::fprintf(stderr, "  skipped: no weights/pointdit.safetensors\n");
    return;
  }
  const smpl::BodyModel model = smpl::BodyModel::load("weights/body/phd_neutral.npz");
  const phd::PointPrior prior = phd::PointPrior::load("weights/pointdit.safetensors");
  const phd::PoseDataset ds = phd::PoseDataset::load("weights/data/cmu_poses.npz");
  const std::vector<int> val = ds.split_frames(1);
  // Consecutive frames of the validation split, the pelvis path moved to start 8 m in front of the camera.
  const phd::Synthesizer synth(model);
  const smpl::Camera K;
  const double R[9] = {1, 0, 0, 0, -1, 0, 0, 0, -1}, C[3] = {0, 1.2, 8};
  const std::vector<double> beta(10, 0.0);
  nn::Rng rng(3);
  std::vector<phd::FrameInput> in;
  for (int t = 0; t < 64; ++t) {
    const size_t f = size_t(val[size_t(t)]), f0 = size_t(val[0]);
    phd::WorldPose w;
    for (int k = 0; k < 72; ++k) w.pose[k] = ds.poses[f * 72 + size_t(k)];
    for (int c = 0; c < 3; ++c) w.transl[c] = ds.transl[f * 3 + size_t(c)] - ds.transl[f0 * 3 + size_t(c)] + (c == 1 ? 0.9 : 0.0);
    const phd::Observation o = synth.observe_with_camera(w, beta, K, R, C, rng);
    phd::FrameInput x;
    std::copy(o.coco, o.coco + 51, x.coco);
    x.K = o.K;
    in.push_back(x);
  }
  const phd::SequenceFitter sf(model, &prior, beta);
  std::vector<phd::FrameFit> per_frame;
  const double fit = bench::median_seconds([&] { per_frame = sf.per_frame().fit(in); }, 3, 0.0);
  std::printf("%-56s %10.3f s %9.1f frames/s\n", "per-frame fits (batches of 32)", fit, 64 / fit);
  int segments = 0;
  const double seq = bench::median_seconds([&] { segments = sf.refine(in, per_frame).segment.back() + 1; }, 3, 0.0);
  std::printf("%-56s %10.3f s %9.1f frames/s (%d segment(s))\n", "sequence stage alone", seq, 64 / seq, segments);
  std::printf("%-56s %10.3f s %9.1f frames/s\n", "video fitting: per-frame fits + sequence stage", fit + seq, 64 / (fit + seq));
  // phd_fit --previous-init: the previous-frame starts as chains side by side (8 of 8 frames here).
  phd::FitOptions chained;
  chained.init = phd::InitSource::Previous;
  const phd::SequenceFitter cf(model, &prior, beta, chained);
  std::vector<phd::FrameFit> chain_fits;
  const double cfit = bench::median_seconds([&] { chain_fits = cf.per_frame().fit(in); }, 3, 0.0);
  std::printf("%-56s %10.3f s %9.1f frames/s\n", "previous-frame chains (8 x 8 frames)", cfit, 64 / cfit);
  const double cseq = bench::median_seconds([&] { cf.refine(in, chain_fits); }, 3, 0.0);
  std::printf("%-56s %10.3f s %9.1f frames/s\n", "video fitting: chains + sequence stage", cfit + cseq, 64 / (cfit + cseq));
}
