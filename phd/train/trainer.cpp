#include "phd/train/trainer.h"

#include <algorithm>
#include <chrono>
#include <cmath>

#include "nn/io/io.h"
#include "nn/io/json.h"
#include "nn/io/parse.h"
#include "nn/io/safetensors.h"
#include "nn/parallel.h"
#include "phd/model/flow.h"
#include "phd/model/prior.h"
#include "smpl/mocap/retarget.h"

namespace phd {

using nn::Shape;
using nn::Tensor;

namespace {

optim::AdamConfig adam_config(const TrainOptions& o) {
  optim::AdamConfig c;
  c.lr = o.lr;
  c.weight_decay = o.weight_decay;
  c.decoupled = true;
  return c;
}

DetectorNoise detector_noise(const TrainOptions& o) {
  DetectorNoise n;
  n.self_occlusion = o.self_occlusion;
  return n;
}

CameraSampling camera_sampling(const TrainOptions& o) {
  CameraSampling c;
  c.roll_sigma_deg = o.roll_sigma_deg;
  return c;
}

std::string options_json(const TrainOptions& o) {
  json::Value v = json::Value::object();
  v.set("batch", o.batch);
  v.set("lr", o.lr);
  v.set("weight_decay", o.weight_decay);
  v.set("warmup", (long long)o.warmup);
  v.set("stage1_steps", (long long)o.stage1_steps);
  v.set("beta_drop", o.beta_drop);
  v.set("seed", (unsigned long long)o.seed);
  v.set("norm_samples", o.norm_samples);
  if (o.sigma_shift != 1.0) v.set("sigma_shift", o.sigma_shift);  // absent: 1 (the runs before the option)
  if (!o.init.empty()) v.set("init", o.init);
  if (o.micro_batches != 1) v.set("micro_batches", o.micro_batches);
  if (o.self_occlusion) v.set("self_occlusion", true);                   // absent: false (the runs before the option)
  if (o.roll_sigma_deg != 3) v.set("roll_sigma_deg", o.roll_sigma_deg);  // absent: 3
  if (o.decay_steps != 0) {  // absent: 0 (the runs before the option); the decay's place depends on the run's length
    v.set("decay_steps", (long long)o.decay_steps);
    v.set("steps", (long long)o.steps);
  }
  return v.dump();
}

// The top-level keys in which two JSON objects differ, as "key: was (now)" pairs; a key
// one side lacks shows as "absent". For the checkpoint's refusals.
std::string json_differences(const std::string& saved, const std::string& now) {
  const json::Value a = json::Value::parse(saved, "checkpoint"), b = json::Value::parse(now, "this run");
  std::string out;
  auto add = [&](const std::string& k, const json::Value* x, const json::Value* y) {
    if (x && y && x->dump() == y->dump()) return;
    out += (out.empty() ? "" : ", ") + k + " " + (x ? x->dump() : "absent") + " (this run: " + (y ? y->dump() : "absent") + ")";
  };
  for (const auto& m : a.members()) add(m.first, &m.second, b.find(m.first));
  for (const auto& m : b.members())
    if (!a.find(m.first)) add(m.first, nullptr, &m.second);
  return out;
}

}  // namespace

double lr_factor(const TrainOptions& opt, long step) {
  double f = opt.warmup > 0 ? std::min(1.0, double(step + 1) / double(opt.warmup)) : 1.0;
  const long decay_from = opt.steps - opt.decay_steps;
  if (opt.decay_steps > 0 && step >= decay_from) {
    // Steps decay_from .. steps - 1 at (i + 1) / decay_steps of the half wave: the last step at 0.
    const double x = double(step - decay_from + 1) / double(opt.decay_steps);
    f *= optim::cosine_decay(std::min(1.0, x), 0.0);
  }
  return f;
}

Trainer::Trainer(const TrainOptions& opt, const PoseDataset& data, const smpl::BodyModel& model)
    : opt_(opt),
      data_(data),
      model_(model),
      synth_(model, camera_sampling(opt), detector_noise(opt)),
      net_(opt.model),
      adam_(net_.params(), adam_config(opt)) {
  if (opt.model.shape_dims > model.B) throw std::invalid_argument("trainer: the model has fewer shape dimensions than the network");
  train_frames_ = data.split_frames(0);
  val_frames_ = data.split_frames(1);
  if (train_frames_.empty() || val_frames_.empty())
    throw std::invalid_argument("trainer: the pose dataset needs train and validation frames");
  if (opt.micro_batches < 1 || opt.micro_batches > opt.batch)
    throw std::invalid_argument("trainer: micro-batches must be between 1 and the batch size");
  for (int c = 0; opt.micro_batches > 1 && c < opt.micro_batches; ++c) {
    replicas_.push_back(std::make_unique<PointDiT>(opt.model));
    part_tapes_.push_back(std::make_unique<nn::Tape<float>>(size_t(64) << 20));
  }
  nn::Rng rng(opt.seed);
  net_.init(rng);
  if (!opt.init.empty()) {  // warm start: the given weights and their normaliser (the network's input space)
    const PointPrior p = PointPrior::load(opt.init);
    try {
      net_.grow_from(p.network());  // the same config, or fewer blocks: the rest start as the identity
    } catch (const std::invalid_argument&) {
      throw nn::IoError(opt.init + ": the weights' network config (" + p.network().config().to_json() + ") is neither this run's (" +
                        opt.model.to_json() + ") nor the same with fewer blocks");
    }
    norm_ = p.normalizer();
    return;
  }
  // The normaliser: over training samples made exactly as the batches are.
  norm_ = PointNormalizer{};
  const Batch b = make_batch(opt.norm_samples, train_frames_, opt.seed * 7777 + 1, true);
  std::vector<std::vector<float>> clouds;
  for (const Observation& o : b.obs) clouds.push_back(o.points);
  norm_ = PointNormalizer::fit(clouds);
}

void Trainer::enable_op_profile() {
  if (!op_profiles_.empty()) return;
  op_profiles_.resize(1 + part_tapes_.size());  // never resized again: the tapes keep pointers into it
  tape_.set_profile(&op_profiles_[0]);
  for (size_t c = 0; c < part_tapes_.size(); ++c) part_tapes_[c]->set_profile(&op_profiles_[c + 1]);
}

nn::TapeProfile Trainer::op_profile() const {
  nn::TapeProfile all;
  for (const nn::TapeProfile& p : op_profiles_) all.merge(p);
  return all;
}

Trainer::Batch Trainer::make_batch(int n, const std::vector<int>& frames, uint64_t stream, bool mirror) const {
  nn::Rng rng(stream);
  std::vector<WorldPose> poses(static_cast<size_t>(n));
  std::vector<std::vector<double>> shapes;
  for (int i = 0; i < n; ++i) {
    const int f = frames[rng.below(frames.size())];
    WorldPose& w = poses[size_t(i)];
    for (int k = 0; k < smpl::kPoseDims; ++k) w.pose[k] = data_.poses[size_t(f) * smpl::kPoseDims + size_t(k)];
    for (int c = 0; c < 3; ++c) w.transl[c] = data_.transl[size_t(f) * 3 + size_t(c)];
    if (mirror && rng.uniform() < 0.5) {
      smpl::mirror_pose(w.pose, w.pose);
      w.transl[0] = -w.transl[0];
    }
    std::vector<double> beta = sample_shape(model_, rng);
    beta.resize(size_t(opt_.model.shape_dims));  // the network sees the leading components
    beta.resize(size_t(model_.B), 0.0);
    shapes.push_back(beta);
  }
  Batch b;
  b.obs = synth_.observe(poses, shapes, stream * 31 + 7);
  const int P = opt_.model.points, K = opt_.model.keypoints, B = opt_.model.shape_dims;
  b.x0.resize(size_t(n) * P * 3);
  b.kp.resize(size_t(n) * K * 3);
  b.crop.resize(size_t(n) * 3);
  b.beta.resize(size_t(n) * B);
  for (int i = 0; i < n; ++i) {
    const Observation& o = b.obs[size_t(i)];
    if (!norm_.empty()) norm_.normalize(o.points.data(), &b.x0[size_t(i) * P * 3]);
    encode_condition(o.coco, o.bbox, o.K, &b.kp[size_t(i) * K * 3], &b.crop[size_t(i) * 3]);
    for (int k = 0; k < B; ++k) b.beta[size_t(i) * B + size_t(k)] = float(o.beta[size_t(k)]);
  }
  return b;
}

double Trainer::step() {
  const int N = opt_.batch, P = opt_.model.points, B = opt_.model.shape_dims;
  const uint64_t stream = opt_.seed * 1000003ULL + uint64_t(step_) * 2 + 1;
  using Clock = std::chrono::steady_clock;
  Clock::time_point t0 = Clock::now();
  const auto lap = [&t0](double& part) {
    const Clock::time_point t = Clock::now();
    part += std::chrono::duration<double>(t - t0).count();
    t0 = t;
  };
  const Batch b = [&] {
    const nn::ThreadLimit one_thread(1);  // many small loops (see the optimiser below)
    return make_batch(N, train_frames_, stream, true);
  }();
  lap(profile_.synthesis);
  nn::Rng rng(stream ^ 0x5DEECE66DULL);
  std::vector<float> xs(b.x0.size()), sig(static_cast<size_t>(N)), beta(b.beta);
  for (int i = 0; i < N; ++i) {
    const double s = sample_level(rng, opt_.sigma_shift);
    sig[size_t(i)] = float(s);
    for (int k = 0; k < P * 3; ++k) {
      const size_t j = size_t(i) * P * 3 + size_t(k);
      xs[j] = float((1 - s) * b.x0[j] + s * rng.normal());
    }
    const bool drop = step_ < opt_.stage1_steps || rng.uniform() < opt_.beta_drop;
    if (drop) std::fill(beta.begin() + i * B, beta.begin() + (i + 1) * B, 0.f);
  }
  lap(profile_.noise);
  double loss = 0;
  const int M = opt_.micro_batches;
  if (M == 1) {
    adam_.zero_grad();
    double fwd = 0, bwd = 0;
    loss = part_step(net_, tape_, b, xs, sig, beta, 0, N, &fwd, &bwd);
    profile_.forward += fwd;
    profile_.backward += bwd;
    lap(fwd);  // only moves the lap's start past the part (its times are counted above)
  } else {
    // This process's parts: all M alone, a contiguous block of them in a process group.
    const bool group = reducer_->ranks() > 1;
    const std::pair<int, int> share = group ? reducer_->share(M) : std::make_pair(0, M);
    const int L = share.second - share.first;
    std::vector<double> part_loss(size_t(M), 0.0), fwd(size_t(M), 0.0), bwd(size_t(M), 0.0);
    nn::parallel_for(L, [&](int64_t k) {
      const int64_t c = share.first + k;
      PointDiT& r = *replicas_[size_t(c)];
      std::copy_n(net_.params().values(), net_.params().size(), r.params().values());
      r.params().zero_grad();
      part_loss[size_t(c)] =
          part_step(r, *part_tapes_[size_t(c)], b, xs, sig, beta, int(c * N / M), int((c + 1) * N / M), &fwd[size_t(c)], &bwd[size_t(c)]);
    });
    double f = 0, g = 0, wall = 0;
    for (int c = 0; c < M; ++c) {
      f += fwd[size_t(c)];
      g += bwd[size_t(c)];
      loss += part_loss[size_t(c)];
    }
    lap(wall);
    profile_.forward += f + g > 0 ? wall * f / (f + g) : 0;
    profile_.backward += f + g > 0 ? wall * g / (f + g) : 0;
    // The gradient: the parts' in part order, one writer per element.
    float* grad = net_.params().grads();
    const int64_t n = net_.params().size();
    if (group) {  // the reducer adds all M in part order (distributed.h): the same additions as below
      part_grads_.resize(size_t(L));
      for (int k = 0; k < L; ++k) {
        std::vector<float>& v = part_grads_[size_t(k)];
        v.assign(replicas_[size_t(share.first + k)]->params().grads(), replicas_[size_t(share.first + k)]->params().grads() + n);
        v.push_back(float(part_loss[size_t(share.first + k)]));
      }
      reduced_.resize(size_t(n) + 1);
      reducer_->reduce(M, part_grads_, size_t(n) + 1, 1.0f, reduced_.data());
      std::copy_n(reduced_.data(), n, grad);
      loss = double(reduced_[size_t(n)]);
    } else {
      constexpr int64_t kChunk = 8192;
      nn::parallel_for((n + kChunk - 1) / kChunk, [&](int64_t q) {
        const int64_t e = std::min(n, (q + 1) * kChunk);
        for (int64_t i = q * kChunk; i < e; ++i) {
          float s = replicas_[0]->params().grads()[i];
          for (int c = 1; c < M; ++c) s += replicas_[size_t(c)]->params().grads()[i];
          grad[i] = s;
        }
      });
    }
    lap(profile_.gradient_sum);
  }
  // Element-wise over 350k values, about a millisecond on one thread: one parallel region
  // per parameter tensor would cost more than it saves when the other core is busy.
  const nn::ThreadLimit one_thread(1);
  optim::clip_grad_norm(net_.params(), 1.0);
  adam_.lr_scale = lr_factor(opt_, step_);
  adam_.step();
  lap(profile_.optimizer);
  ++profile_.steps;
  ++step_;
  return loss;
}

double Trainer::part_step(PointDiT& net, nn::Tape<float>& tp, const Batch& b, const std::vector<float>& xs, const std::vector<float>& sig,
                          const std::vector<float>& beta, int n0, int n1, double* fwd, double* bwd) {
  using Clock = std::chrono::steady_clock;
  const Clock::time_point t0 = Clock::now();
  const int N = opt_.batch, n = n1 - n0, P = opt_.model.points, K = opt_.model.keypoints, B = opt_.model.shape_dims;
  const size_t p3 = size_t(P) * 3;
  tp.reset();
  PointDiTInput in;
  in.x = tp.constant(Shape{n, P, 3}, &xs[size_t(n0) * p3]);
  in.sigma = tp.constant(Shape{n, 1}, &sig[size_t(n0)]);
  in.beta = tp.constant(Shape{n, B}, &beta[size_t(n0) * size_t(B)]);
  in.kp = tp.constant(Shape{n, K, 3}, &b.kp[size_t(n0) * size_t(K) * 3]);
  in.crop = tp.constant(Shape{n, 3}, &b.crop[size_t(n0) * 3]);
  const Tensor<float> out = net.forward(tp, in);
  const Tensor<float> x0hat = nn::sub(tp, in.x, nn::mul(tp, nn::reshape(tp, in.sigma, Shape{n, 1, 1}), out));
  Tensor<float> loss = nn::mse_loss(tp, x0hat, tp.constant(Shape{n, P, 3}, &b.x0[size_t(n0) * p3]));
  if (n != N) loss = nn::scale(tp, loss, double(n) / double(N));
  const Clock::time_point t1 = Clock::now();
  tp.backward(loss);
  *fwd = std::chrono::duration<double>(t1 - t0).count();
  *bwd = std::chrono::duration<double>(Clock::now() - t1).count();
  return loss.item();
}

std::vector<float> Trainer::sample_points(const Batch& b, bool with_beta, int steps, double guidance, uint64_t seed) const {
  const int N = int(b.obs.size()), P = opt_.model.points, K = opt_.model.keypoints, B = opt_.model.shape_dims;
  const size_t p3 = size_t(P) * 3;
  const std::vector<float> zero(b.beta.size(), 0.f);
  // The frames in two parts sampled in one parallel loop, each on its own tape; the
  // starting noise drawn first, in the order the sampler would draw it. With the AVX2 GEMM
  // a sample does not depend on the rest of its batch, so the samples are those of one
  // batch; the part count is fixed (not the thread count) because Eigen's blocking, the
  // fallback elsewhere, may depend on the product's size.
  nn::Rng rng(seed);
  std::vector<float> noise(size_t(N) * p3), x(noise.size());
  for (float& e : noise) e = float(rng.normal());
  const int parts = std::min(N, 2);
  std::vector<std::unique_ptr<nn::Tape<float>>> tapes;
  for (int c = 1; c < parts; ++c) tapes.push_back(std::make_unique<nn::Tape<float>>(size_t(64) << 20));
  nn::parallel_for(parts, [&](int64_t c) {
    const int n0 = int(c * N / parts), n = int((c + 1) * N / parts) - n0;
    nn::Tape<float>& tp = c == 0 ? sample_tape_ : *tapes[size_t(c - 1)];
    Velocity v = [&](const std::vector<float>& xs, double s, bool conditional, std::vector<float>* out) {
      tp.reset();
      nn::NoGrad<float> ng(tp);
      const std::vector<float> sig(static_cast<size_t>(n), float(s));
      PointDiTInput in;
      in.x = tp.constant(Shape{n, P, 3}, xs.data());
      in.sigma = tp.constant(Shape{n, 1}, sig.data());
      in.beta = tp.constant(Shape{n, B}, (conditional && with_beta ? b.beta.data() : zero.data()) + size_t(n0) * size_t(B));
      in.kp = tp.constant(Shape{n, K, 3}, &b.kp[size_t(n0) * size_t(K) * 3]);
      in.crop = tp.constant(Shape{n, 3}, &b.crop[size_t(n0) * 3]);
      const Tensor<float> y = net_.forward(tp, in);
      out->assign(y.data, y.data + y.numel());
    };
    SamplerOptions so;
    so.schedule.steps = steps;
    so.guidance = with_beta ? guidance : 1.0;
    const std::vector<float> part_noise(noise.begin() + std::ptrdiff_t(size_t(n0) * p3),
                                        noise.begin() + std::ptrdiff_t(size_t(n0 + n) * p3));
    nn::Rng unused(0);
    const std::vector<float> y = sample(v, size_t(n) * p3, so, unused, nullptr, nullptr, &part_noise);
    std::copy(y.begin(), y.end(), x.begin() + std::ptrdiff_t(size_t(n0) * p3));
  });
  return x;
}

ValidationSamples Trainer::validation_samples(int frames, int sampler_steps, double guidance, int split) {
  const int P = opt_.model.points;
  const size_t J3 = size_t(smpl::kJoints) * 3;
  const std::vector<int> pool = split == 1 ? val_frames_ : data_.split_frames(split);
  if (pool.empty()) throw std::invalid_argument("trainer: the pose dataset has no frame in split " + std::to_string(split));
  const Batch b = make_batch(frames, pool, 12345, false);
  ValidationSamples r;
  r.frames = frames;
  r.truth.resize(size_t(frames) * J3);
  r.mean_pose.resize(size_t(frames) * J3);
  // The pelvis-relative joints of one frame's points [P, 3] into out [24, 3].
  const auto joints = [](const float* points, float* out) {
    const float* pelvis = points + size_t(kPelvisPoint) * 3;
    for (size_t k = 0; k < size_t(smpl::kJoints) * 3; ++k) out[k] = pelvis[k] - pelvis[k % 3];
  };
  for (int i = 0; i < frames; ++i) {
    joints(b.obs[size_t(i)].points.data(), &r.truth[size_t(i) * J3]);
    std::copy_n(&norm_.mean[size_t(kPelvisPoint) * 3], J3, &r.mean_pose[size_t(i) * J3]);
  }
  std::vector<float> pred(size_t(P) * 3);
  for (int pass = 0; pass < 2; ++pass) {
    const std::vector<float> x = sample_points(b, pass == 0, sampler_steps, guidance, 99);
    std::vector<float>& out = pass == 0 ? r.with_beta : r.no_beta;
    out.resize(size_t(frames) * J3);
    for (int i = 0; i < frames; ++i) {
      norm_.denormalize(&x[size_t(i) * P * 3], pred.data());
      std::copy_n(&pred[size_t(kPelvisPoint) * 3], J3, &out[size_t(i) * J3]);
    }
  }
  return r;
}

void Trainer::save_checkpoint(const std::string& path) const {
  nn::SafeTensors st;
  const auto& ps = net_.params();
  for (int i = 0; i < ps.count(); ++i) {
    const auto& e = ps.entry(i);
    st.add_f32("net/" + e.name, std::vector<int64_t>(e.shape.d, e.shape.d + e.shape.ndim), ps.values() + e.offset);
  }
  st.add_f32("adam/m", {int64_t(adam_.m().size())}, adam_.m().data());
  st.add_f32("adam/v", {int64_t(adam_.v().size())}, adam_.v().data());
  st.add_f32("norm/mean", {int64_t(norm_.mean.size())}, norm_.mean.data());
  st.add_f32("norm/std", {int64_t(norm_.stddev.size())}, norm_.stddev.data());
  st.metadata["config"] = opt_.model.to_json();
  st.metadata["train_options"] = options_json(opt_);
  st.metadata["step"] = std::to_string(step_);
  st.metadata["adam_steps"] = std::to_string(adam_.steps());
  if (!history_.empty()) st.metadata["history"] = history_;
  st.save(path);
}

void Trainer::load_checkpoint(const std::string& path) {
  const nn::SafeTensors st = nn::SafeTensors::load(path);
  st.require_checksum();
  auto meta = [&](const char* k) {
    auto it = st.metadata.find(k);
    if (it == st.metadata.end()) throw nn::IoError(path + ": not a training checkpoint (no \"" + k + "\")");
    return it->second;
  };
  if (meta("config") != opt_.model.to_json())
    throw nn::IoError(
        path + ": the checkpoint's network config differs from this run's: " + json_differences(meta("config"), opt_.model.to_json()));
  if (meta("train_options") != options_json(opt_))
    throw nn::IoError(
        path + ": the checkpoint was made with other training options: " + json_differences(meta("train_options"), options_json(opt_)));
  // Every value checked before any is used: a damaged checkpoint must not train on.
  auto finite = [&](const std::vector<float>& v, const std::string& name, bool non_negative) {
    for (size_t i = 0; i < v.size(); ++i)
      if (!std::isfinite(v[i]) || (non_negative && v[i] < 0))
        throw nn::IoError(path + ": tensor \"" + name + "\" value " + std::to_string(i) + " is " +
                          (std::isfinite(v[i]) ? "negative" : "not finite"));
    return v;
  };
  long step = 0, adam_steps = 0;
  try {
    step = long(nn::parse_integer(meta("step"), 0, opt_.steps, "\"step\""));
    adam_steps = long(nn::parse_integer(meta("adam_steps"), 0, opt_.steps, "\"adam_steps\""));
  } catch (const std::invalid_argument& e) {
    throw nn::IoError(path + ": " + e.what() + " (the run has " + std::to_string(opt_.steps) + " steps)");
  }
  auto& ps = net_.params();
  std::vector<std::vector<float>> values;
  for (int i = 0; i < ps.count(); ++i) {
    const auto& e = ps.entry(i);
    values.push_back(
        finite(st.read_f32("net/" + e.name, std::vector<int64_t>(e.shape.d, e.shape.d + e.shape.ndim)), "net/" + e.name, false));
  }
  // Shapes checked too: a checkpoint edited or written elsewhere (with a valid checksum)
  // must not leave the optimiser or the normaliser a different size from the network.
  const std::vector<int64_t> adam_shape{int64_t(adam_.m().size())}, norm_shape{int64_t(norm_.mean.size())};
  const std::vector<float> m = finite(st.read_f32("adam/m", adam_shape), "adam/m", false),
                           v = finite(st.read_f32("adam/v", adam_shape), "adam/v", true);
  std::vector<float> mean = finite(st.read_f32("norm/mean", norm_shape), "norm/mean", false),
                     stddev = finite(st.read_f32("norm/std", norm_shape), "norm/std", true);
  for (size_t i = 0; i < stddev.size(); ++i)
    if (!(stddev[i] > 0)) throw nn::IoError(path + ": tensor \"norm/std\" value " + std::to_string(i) + " is zero");
  for (int i = 0; i < ps.count(); ++i) std::copy(values[size_t(i)].begin(), values[size_t(i)].end(), ps.values() + ps.entry(i).offset);
  adam_.set_state(adam_steps, m, v, {});
  norm_.mean = std::move(mean);
  norm_.stddev = std::move(stddev);
  step_ = step;
  const auto h = st.metadata.find("history");
  history_ = h == st.metadata.end() ? "" : h->second;
}

void Trainer::save_weights(const std::string& path, const std::vector<std::pair<std::string, std::string>>& notes) const {
  nn::SafeTensors st;
  const auto& ps = net_.params();
  for (int i = 0; i < ps.count(); ++i) {
    const auto& e = ps.entry(i);
    st.add_f32(e.name, std::vector<int64_t>(e.shape.d, e.shape.d + e.shape.ndim), ps.values() + e.offset);
  }
  st.add_f32("norm.mean", {smpl::kPoints, 3}, norm_.mean.data());
  st.add_f32("norm.std", {smpl::kPoints, 3}, norm_.stddev.data());
  st.metadata["config"] = opt_.model.to_json();
  st.metadata["format"] = "phd-pointdit-1";
  for (const auto& kv : notes) st.metadata[kv.first] = kv.second;
  st.save(path);
}

}  // namespace phd
