#include "eval/baselines/gmm.h"

#include <Eigen/Cholesky>
#include <Eigen/Core>
#include <algorithm>
#include <cmath>
#include <limits>
#include <stdexcept>

#include "nn/io/io.h"
#include "nn/io/npz.h"
#include "nn/parallel.h"
#include "nn/rng.h"

namespace phd {

namespace {

using MatX = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;
using MapX = Eigen::Map<const MatX>;
constexpr double kLog2Pi = 1.8378770664093454836;

double sq_dist(const double* a, const double* b, int D) {
  double s = 0;
  for (int j = 0; j < D; ++j) s += (a[j] - b[j]) * (a[j] - b[j]);
  return s;
}

// Per-component log N(x_i | mu_k, Sigma_k) + log w_k for every point: [K][n].
// One task per component (one writer each); within it Eigen runs single-threaded
// (EIGEN_DONT_PARALLELIZE), so the values do not depend on the thread count.
std::vector<std::vector<double>> component_log_densities(const MapX& X, const Gmm& g) {
  const int n = int(X.rows()), D = g.D;
  std::vector<std::vector<double>> lp(size_t(g.K), std::vector<double>(size_t(n)));
  nn::parallel_for(g.K, [&](int64_t k) {
    const Eigen::Map<const MatX> S(g.covars.data() + k * D * D, D, D);
    const Eigen::LLT<Eigen::MatrixXd> llt{Eigen::MatrixXd(S)};
    const Eigen::Map<const Eigen::RowVectorXd> mu(g.means.data() + k * D, D);
    Eigen::MatrixXd Y = (X.rowwise() - mu).transpose();  // [D, n]
    llt.matrixL().solveInPlace(Y);
    const Eigen::MatrixXd L = llt.matrixL();
    double logdet = 0;
    for (int j = 0; j < D; ++j) logdet += 2 * std::log(L(j, j));
    const double c = std::log(g.weights[size_t(k)]) - 0.5 * (D * kLog2Pi + logdet);
    for (int i = 0; i < n; ++i) lp[size_t(k)][size_t(i)] = c - 0.5 * Y.col(i).squaredNorm();
  });
  return lp;
}

}  // namespace

Gmm Gmm::fit(const std::vector<double>& Xv, int n, int D, const GmmOptions& opt, const std::function<void(int, double)>& progress) {
  const int K = opt.components;
  if (D < 1 || K < 1 || n < K || int64_t(Xv.size()) != int64_t(n) * D)
    throw std::invalid_argument("Gmm::fit: need X [n, D] with n >= components >= 1");
  const MapX X(Xv.data(), n, D);
  const double* x = Xv.data();
  nn::Rng rng(opt.seed);

  // k-means++ seeding.
  std::vector<double> centres(size_t(K) * D);
  std::vector<double> d2(size_t(n), std::numeric_limits<double>::infinity());
  int pick = int(rng.below(uint64_t(n)));
  for (int k = 0; k < K; ++k) {
    std::copy(x + int64_t(pick) * D, x + int64_t(pick + 1) * D, centres.begin() + int64_t(k) * D);
    const double* c = centres.data() + int64_t(k) * D;
    nn::parallel_for(n, [&](int64_t i) { d2[size_t(i)] = std::min(d2[size_t(i)], sq_dist(x + i * D, c, D)); });
    if (k + 1 == K) break;
    double total = 0;
    for (double v : d2) total += v;
    const double u = rng.uniform() * total;
    double acc = 0;
    pick = n - 1;
    for (int i = 0; i < n; ++i) {
      acc += d2[size_t(i)];
      if (acc > u) {
        pick = i;
        break;
      }
    }
  }
  // Lloyd steps.
  std::vector<int> label(size_t(n), 0);
  auto assign = [&] {
    nn::parallel_for(n, [&](int64_t i) {
      double best = std::numeric_limits<double>::infinity();
      for (int k = 0; k < K; ++k) {
        const double d = sq_dist(x + i * D, centres.data() + int64_t(k) * D, D);
        if (d < best) {
          best = d;
          label[size_t(i)] = k;
        }
      }
    });
  };
  assign();
  for (int it = 0; it < opt.kmeans_iterations; ++it) {
    std::vector<double> sum(size_t(K) * D, 0.0);
    std::vector<int> count(size_t(K), 0);
    for (int i = 0; i < n; ++i) {
      const int k = label[size_t(i)];
      ++count[size_t(k)];
      for (int j = 0; j < D; ++j) sum[size_t(k * D + j)] += x[int64_t(i) * D + j];
    }
    for (int k = 0; k < K; ++k)
      if (count[size_t(k)] > 0)
        for (int j = 0; j < D; ++j) centres[size_t(k * D + j)] = sum[size_t(k * D + j)] / count[size_t(k)];
    assign();
  }

  // The mixture from the hard assignment; then EM on soft responsibilities.
  Gmm g;
  g.K = K;
  g.D = D;
  g.means = centres;
  g.covars.assign(size_t(K) * D * D, 0.0);
  g.weights.assign(size_t(K), 0.0);
  std::vector<double> resp(size_t(n) * K, 0.0);  // [n, K]
  for (int i = 0; i < n; ++i) resp[size_t(i) * K + size_t(label[size_t(i)])] = 1.0;

  auto m_step = [&] {
    nn::parallel_for(K, [&](int64_t k) {
      double Nk = 0;
      Eigen::RowVectorXd mu = Eigen::RowVectorXd::Zero(D);
      for (int i = 0; i < n; ++i) {
        const double r = resp[size_t(i) * K + size_t(k)];
        Nk += r;
        mu += r * X.row(i);
      }
      Nk = std::max(Nk, 1e-10);
      mu /= Nk;
      MatX W = X.rowwise() - mu;
      for (int i = 0; i < n; ++i) W.row(i) *= std::sqrt(resp[size_t(i) * K + size_t(k)]);
      Eigen::MatrixXd S = (W.transpose() * W) / Nk;
      S = 0.5 * (S + S.transpose());
      S.diagonal().array() += opt.ridge;
      g.weights[size_t(k)] = Nk / n;
      for (int j = 0; j < D; ++j) g.means[size_t(k * D + j)] = mu[j];
      for (int a = 0; a < D; ++a)
        for (int b = 0; b < D; ++b) g.covars[size_t((k * D + a) * D + b)] = S(a, b);
    });
    double wsum = 0;
    for (double w : g.weights) wsum += w;
    for (double& w : g.weights) w = std::max(w / wsum, 1e-300);
  };
  m_step();
  for (int it = 0; it < opt.iterations; ++it) {
    const std::vector<std::vector<double>> lp = component_log_densities(X, g);
    std::vector<double> ll(static_cast<size_t>(n));
    nn::parallel_for(n, [&](int64_t i) {
      double m = -std::numeric_limits<double>::infinity();
      for (int k = 0; k < K; ++k) m = std::max(m, lp[size_t(k)][size_t(i)]);
      double s = 0;
      for (int k = 0; k < K; ++k) s += std::exp(lp[size_t(k)][size_t(i)] - m);
      for (int k = 0; k < K; ++k) resp[size_t(i) * K + size_t(k)] = std::exp(lp[size_t(k)][size_t(i)] - m) / s;
      ll[size_t(i)] = m + std::log(s);
    });
    double total = 0;
    for (double v : ll) total += v;
    m_step();
    if (progress) progress(it + 1, total / n);
  }
  g.finalize();
  return g;
}

void Gmm::finalize() {
  if (K < 1 || D < 1 || means.size() != size_t(K) * D || covars.size() != size_t(K) * D * D || weights.size() != size_t(K))
    throw std::invalid_argument("Gmm: means [K, D], covars [K, D, D] and weights [K] do not agree");
  prec_.assign(size_t(K) * D * D, 0.0);
  cst_.assign(size_t(K), 0.0);
  logdet_.assign(size_t(K), 0.0);
  for (int k = 0; k < K; ++k) {
    const Eigen::Map<const MatX> S(covars.data() + int64_t(k) * D * D, D, D);
    const Eigen::LLT<Eigen::MatrixXd> llt{Eigen::MatrixXd(S)};
    if (llt.info() != Eigen::Success) throw std::invalid_argument("Gmm: covariance " + std::to_string(k) + " is not positive definite");
    if (!(weights[size_t(k)] > 0)) throw std::invalid_argument("Gmm: weight " + std::to_string(k) + " is not positive");
    const Eigen::MatrixXd L = llt.matrixL();
    double logdet = 0;
    for (int j = 0; j < D; ++j) logdet += 2 * std::log(L(j, j));
    Eigen::MatrixXd P = llt.solve(Eigen::MatrixXd::Identity(D, D));
    P = 0.5 * (P + P.transpose());
    for (int a = 0; a < D; ++a)
      for (int b = 0; b < D; ++b) prec_[size_t((int64_t(k) * D + a) * D + b)] = P(a, b);
    logdet_[size_t(k)] = logdet;
    cst_[size_t(k)] = -std::log(weights[size_t(k)]) + 0.5 * logdet;
  }
}

namespace {

// 0.5 d^T P d with d = x - mu; g (if non-null) = P d.
double half_maha(const double* x, const double* mu, const double* P, int D, double* d, double* g) {
  for (int j = 0; j < D; ++j) d[j] = x[j] - mu[j];
  double q = 0;
  for (int a = 0; a < D; ++a) {
    const double* row = P + int64_t(a) * D;
    double s = 0;
    for (int b = 0; b < D; ++b) s += row[b] * d[b];
    if (g) g[a] = s;
    q += s * d[a];
  }
  return 0.5 * q;
}

}  // namespace

double Gmm::log_density(const double* x) const {
  std::vector<double> d(static_cast<size_t>(D)), lp(static_cast<size_t>(K));
  double m = -std::numeric_limits<double>::infinity();
  for (int k = 0; k < K; ++k) {
    const double q = half_maha(x, means.data() + int64_t(k) * D, prec_.data() + int64_t(k) * D * D, D, d.data(), nullptr);
    lp[size_t(k)] = -cst_[size_t(k)] - q - 0.5 * D * kLog2Pi;
    m = std::max(m, lp[size_t(k)]);
  }
  double s = 0;
  for (int k = 0; k < K; ++k) s += std::exp(lp[size_t(k)] - m);
  return m + std::log(s);
}

double Gmm::mean_log_likelihood(const std::vector<double>& X, int n) const {
  if (int64_t(X.size()) != int64_t(n) * D) throw std::invalid_argument("Gmm::mean_log_likelihood: X must be [n, D]");
  std::vector<double> ll(static_cast<size_t>(n));
  nn::parallel_for(n, [&](int64_t i) { ll[size_t(i)] = log_density(X.data() + i * D); });
  double s = 0;
  for (double v : ll) s += v;
  return n > 0 ? s / n : 0;
}

double Gmm::energy(const double* x, double* grad, int* best) const {
  std::vector<double> d(static_cast<size_t>(D)), g(static_cast<size_t>(D));
  double e = std::numeric_limits<double>::infinity();
  int kb = 0;
  for (int k = 0; k < K; ++k) {
    const double q = half_maha(x, means.data() + int64_t(k) * D, prec_.data() + int64_t(k) * D * D, D, d.data(), grad ? g.data() : nullptr);
    const double v = q + cst_[size_t(k)];
    if (v < e) {
      e = v;
      kb = k;
      if (grad) std::copy(g.begin(), g.end(), grad);
    }
  }
  if (best) *best = kb;
  return e;
}

int Gmm::heaviest() const {
  int b = 0;
  for (int k = 1; k < K; ++k)
    if (weights[size_t(k)] > weights[size_t(b)]) b = k;
  return b;
}

void Gmm::save(const std::string& path) const {
  npz::NpzFile f;
  f.set("means", npz::Array::from_f64({K, D}, means));
  f.set("covars", npz::Array::from_f64({K, D, D}, covars));
  f.set("weights", npz::Array::from_f64({K}, weights));
  f.save(path, /*compress=*/true);
}

Gmm Gmm::load(const std::string& path) {
  const npz::NpzFile f = npz::NpzFile::load(path);
  const npz::Array& m = f.at("means");
  const npz::Array& c = f.at("covars");
  const npz::Array& w = f.at("weights");
  if (m.shape.size() != 2 || c.shape.size() != 3 || w.shape.size() != 1 || c.shape[0] != m.shape[0] || w.shape[0] != m.shape[0] ||
      c.shape[1] != m.shape[1] || c.shape[2] != m.shape[1] || m.shape[0] < 1 || m.shape[1] < 1)
    throw nn::IoError(path + ": expected means [K, D], covars [K, D, D], weights [K]");
  Gmm g;
  g.K = int(m.shape[0]);
  g.D = int(m.shape[1]);
  g.means = m.to_f64();
  g.covars = c.to_f64();
  g.weights = w.to_f64();
  g.finalize();
  return g;
}

namespace {

template <typename T>
void gmm_energy_backward(const nn::Node<T>& n) {
  const nn::Tensor<T>& theta = n.in[0];
  if (!theta.grad) return;
  const nn::Tensor<T>& G = n.in[1];  // [N, D], the saved gradients
  const int N = theta.dim(0), D = theta.dim(1);
  nn::parallel_for(N, [&](int64_t i) {
    const T go = n.out.grad[i];
    for (int j = 0; j < D; ++j) theta.grad[i * D + j] += go * G.data[i * D + j];
  });
}

}  // namespace

template <typename T>
nn::Tensor<T> gmm_energy(nn::Tape<T>& tp, const Gmm& gmm, const nn::Tensor<T>& theta) {
  if (theta.ndim() != 2 || theta.dim(1) != gmm.D || gmm.precisions().empty())
    throw std::invalid_argument("gmm_energy: theta [N, " + std::to_string(gmm.D) + "] and a finalized mixture, got " + theta.shape.str());
  const int N = theta.dim(0), D = gmm.D;
  nn::Tensor<T> out = tp.empty(nn::Shape{N});
  nn::Tensor<T> G = tp.empty(nn::Shape{N, D});
  nn::parallel_for(N, [&](int64_t i) {
    std::vector<double> x(static_cast<size_t>(D)), g(static_cast<size_t>(D));
    for (int j = 0; j < D; ++j) x[size_t(j)] = double(theta.data[i * D + j]);
    out.data[i] = T(gmm.energy(x.data(), g.data()));
    for (int j = 0; j < D; ++j) G.data[i * D + j] = T(g[size_t(j)]);
  });
  return nn::custom(tp, {theta, G}, out, &gmm_energy_backward<T>, nullptr, 2.0 * N * gmm.K * D * D);
}

template nn::Tensor<float> gmm_energy(nn::Tape<float>&, const Gmm&, const nn::Tensor<float>&);
template nn::Tensor<double> gmm_energy(nn::Tape<double>&, const Gmm&, const nn::Tensor<double>&);

}  // namespace phd
