// phd/train/trainer.h — trains PointDiT with rectified flow on samples made on the fly:
// poses of the dataset's train split (mirrored half the time), shapes from the body
// model's prior, phone cameras and detector-like keypoints (phd/data/synth.h).
//
// A step: N samples; s = shift(sigmoid(N(0, 1))) each (the sampler's shift k:
// s = k u / (1 + (k - 1) u), TrainOptions::sigma_shift); x_s = (1 - s) x0 + s eps;
// x0_hat = x_s - s net(x_s, s, keypoints, beta); loss MSE(x0_hat, x0); AdamW with
// linear warm-up, grad-norm clip 1.0. beta is zero for the first `stage1_steps`
// (curriculum: pose from the condition first), then the true beta, dropped to zero
// with probability 0.2 (so guidance works). Everything a step draws comes from
// (seed, step): a resumed run repeats the same losses bit for bit.
//
// Data parallel (phd/train/distributed.h): the batch's `micro_batches` parts (consecutive
// samples of the one batch drawn from (seed, step)) are shared over the process group's
// ranks in contiguous blocks; each rank computes its parts' gradients and the reducer sums
// all M in part order, the same additions as one process makes, so a run on any number of
// processes gives the same weights as one (every rank draws the whole batch: synthesis is
// repeated, the network's work is shared).
#pragma once

#include <memory>
#include <string>

#include "optim/adam.h"
#include "phd/data/synth.h"
#include "phd/model/condition.h"
#include "phd/model/pointdit.h"
#include "phd/train/distributed.h"
#include "phd/train/motion_data.h"

namespace phd {

struct TrainOptions {
  PointDiTConfig model;
  long steps = 20000;
  int batch = 32;
  double lr = 3e-4, weight_decay = 0.01;
  long warmup = 500;
  // The last decay_steps steps of the run take the learning rate from lr down to 0 along a
  // half cosine (warm-up, constant, decay); 0: constant after the warm-up. With a decay the
  // run's length is part of the checkpoint's options (a resume must keep it).
  long decay_steps = 0;
  long stage1_steps = 2000;
  double beta_drop = 0.2;
  uint64_t seed = 1;
  int norm_samples = 2048;   // training samples that fix the point normaliser
  double sigma_shift = 1.0;  // training levels drawn shifted like the sampler's schedule (phd::sample_level)
  std::string init;          // weights (phd_train's output) to start from: network and normaliser; empty: fresh.
                             // Of this config, or of fewer blocks (PointDiT::grow_from: the rest start as the identity)
  // The batch cut into this many parts of consecutive samples, each run forward and backward
  // on its own copy of the network and tape in one parallel loop (one thread per part: no
  // fine-grained parallel regions, so no waiting on a descheduled thread at every op); the
  // parts' gradients summed in part order. The results depend on this number, never on the
  // thread count. 1: the whole batch on one tape, the ops parallel inside.
  int micro_batches = 1;
  // The synthetic detections hide the points the body hides (DetectorNoise::self_occlusion,
  // phd/data/synth.h): the condition then tells the network a hidden point from a seen one.
  bool self_occlusion = false;
  // The synthetic cameras' roll about their axis, N(0, roll_sigma_deg^2) (CameraSampling).
  double roll_sigma_deg = 3;
};

// The learning rate's factor at 0-based step `step` of a run of opt.steps steps: a linear
// warm-up over opt.warmup steps, then 1, then a half cosine to 0 over the last
// opt.decay_steps steps (the warm-up's factor taken too where the two overlap).
double lr_factor(const TrainOptions& opt, long step);

// Wall-clock seconds of each part of the steps run so far (phd_train --profile).
struct StepProfile {
  long steps = 0;
  double synthesis = 0;              // poses, shapes, cameras, keypoints, normalised clouds (make_batch)
  double noise = 0;                  // levels and noised clouds
  double forward = 0, backward = 0;  // with micro-batches: the parallel loop's wall time, split as the parts' own times
  double gradient_sum = 0;           // micro-batches: the parts' gradients into the network's
  double optimizer = 0;              // clip and AdamW
};

// The validation frames' joints [frames, 24, 3] (metres): the truth (pelvis-relative), one prior
// sample with the true beta, one with beta zeroed, and the normaliser's mean pose (as the
// network's points are: about the pelvis). Scored by
// eval::score_validation (eval/validation.h).
struct ValidationSamples {
  int frames = 0;
  std::vector<float> truth, with_beta, no_beta, mean_pose;
};

class Trainer {
 public:
  Trainer(const TrainOptions& opt, const PoseDataset& data, const smpl::BodyModel& model);

  double step();  // one optimisation step; returns its loss
  // The process group the micro-batches are shared over (default: this process alone); not
  // owned, must outlive the trainer.
  void set_reducer(GradientReducer* reducer) { reducer_ = reducer; }
  long steps_done() const { return step_; }
  // One 5-step guided sample per validation frame (fixed frames of the split: 1 validation,
  // 2 held-out motion kinds; seed 12345).
  ValidationSamples validation_samples(int frames, int sampler_steps = 5, double guidance = 1.5, int split = 1);
  bool has_split(int split) const { return !data_.split_frames(split).empty(); }
  const StepProfile& profile() const { return profile_; }
  // From now on, time the steps' tapes per op kind (phd_train --profile; off by default: the
  // tapes then read no clock). op_profile(): the totals so far, summed over the parts' tapes
  // (with micro-batches, the seconds of the parts' threads added up, not wall time).
  void enable_op_profile();
  nn::TapeProfile op_profile() const;
  // The run's validation history as its caller keeps it (text; phd_train: one line per
  // round), carried in the checkpoint so that a resumed run's curve goes back to its start.
  std::string& history() { return history_; }

  const PointDiT& net() const { return net_; }
  const PointNormalizer& normalizer() const { return norm_; }
  // Everything needed to continue (weights, optimizer moments, step, normaliser) in one
  // safetensors file; atomic. load_checkpoint refuses a file made with other options.
  void save_checkpoint(const std::string& path) const;
  void load_checkpoint(const std::string& path);
  // The shipped weights: the network, the normaliser, the config and the given notes.
  void save_weights(const std::string& path, const std::vector<std::pair<std::string, std::string>>& notes) const;

 private:
  TrainOptions opt_;
  const PoseDataset& data_;
  const smpl::BodyModel& model_;
  Synthesizer synth_;
  PointDiT net_;
  optim::Adam<float> adam_;
  PointNormalizer norm_;
  std::vector<int> train_frames_, val_frames_;
  long step_ = 0;
  StepProfile profile_;
  std::vector<nn::TapeProfile> op_profiles_;  // enable_op_profile(): one per tape (tape_, then the parts')
  std::string history_;
  nn::Tape<float> tape_{size_t(64) << 20};  // reused by every step: no allocation in the loop
  mutable nn::Tape<float> sample_tape_{size_t(64) << 20};
  // micro_batches > 1: per part a copy of the network (its gradients) and a tape.
  std::vector<std::unique_ptr<PointDiT>> replicas_;
  std::vector<std::unique_ptr<nn::Tape<float>>> part_tapes_;
  GradientReducer local_reducer_;
  GradientReducer* reducer_ = &local_reducer_;
  std::vector<std::vector<float>> part_grads_;  // this rank's parts' gradients (+ the part's loss)
  std::vector<float> reduced_;

  struct Batch {
    std::vector<float> x0, kp, crop, beta;  // [N*P*3], [N*K*3], [N*3], [N*B]
    std::vector<Observation> obs;
  };
  Batch make_batch(int n, const std::vector<int>& frames, uint64_t stream, bool mirror) const;
  // Forward and backward of samples [n0, n1) of the step on `net` and `tp` with the loss
  // scaled by (n1 - n0) / N (the parts' losses and gradients add up to the batch mean's);
  // returns the part's loss; fwd/bwd: its seconds.
  double part_step(PointDiT& net, nn::Tape<float>& tp, const Batch& b, const std::vector<float>& xs, const std::vector<float>& sig,
                   const std::vector<float>& beta, int n0, int n1, double* fwd, double* bwd);
  std::vector<float> sample_points(const Batch& b, bool with_beta, int steps, double guidance, uint64_t seed) const;
};

}  // namespace phd
