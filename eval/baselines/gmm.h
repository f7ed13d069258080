// eval/baselines/gmm.h — a full-covariance Gaussian mixture, fitted by EM, and SMPLify's
// "max-mixture" pose prior on the tape (Bogo et al. 2016, §3.2; the SMPLify-X / SPIN
// MaxMixturePrior).
//
// The mixture is over any dimension D; the pose prior uses D = 69, the axis-angle
// rotations of joints 1..23 (theta, pose[3..71]).
//
// Fitting (Gmm::fit): k-means++ seeding from an explicit nn::Rng seed (first centre
// uniform, then each next one drawn with probability proportional to the squared
// distance to the nearest chosen centre), a fixed number of Lloyd steps, the mixture
// initialised from that hard assignment, then a fixed number of EM iterations. Every
// covariance gets a ridge (1e-4 I by default) after each M-step so that dimensions the
// data never moves stay invertible. Deterministic for any thread count: parallel loops
// run over points (E-step, one writer per point) or over components (M-step, one writer
// per component), and every sum over points is taken in point order.
//
// File (.npz): means [K, D] f8, covars [K, D, D] f8, weights [K] f8.
//
// Max-mixture energy of one pose x [D]:
//   E(x) = min_k ( 0.5 (x - mu_k)^T Sigma_k^-1 (x - mu_k) - log w_k + 0.5 log det Sigma_k )
// i.e. minus the log of the largest weighted component density, up to the constant
// 0.5 D log(2 pi). Its gradient is Sigma_k*^-1 (x - mu_k*) for the minimising k*.
#pragma once

#include <cstdint>
#include <functional>
#include <string>
#include <vector>

#include "nn/ops.h"

namespace phd {

struct GmmOptions {
  int components = 8;
  int iterations = 100;        // EM iterations (fixed: no convergence test)
  int kmeans_iterations = 10;  // Lloyd steps after the k-means++ seeding
  double ridge = 1e-4;         // added to every covariance's diagonal
  uint64_t seed = 1;
};

class Gmm {
 public:
  int K = 0, D = 0;
  std::vector<double> means;    // [K, D]
  std::vector<double> covars;   // [K, D, D]
  std::vector<double> weights;  // [K], summing to 1

  // Fits X [n, D] (row-major). progress(iteration, mean log-likelihood) after each EM
  // iteration (the likelihood of the parameters before that iteration's M-step).
  // Throws std::invalid_argument when n < components or D < 1.
  static Gmm fit(const std::vector<double>& X, int n, int D, const GmmOptions& opt,
                 const std::function<void(int, double)>& progress = nullptr);

  // Computes the precisions, log-determinants and component constants from means,
  // covars and weights (fit and load call it; call it after editing them by hand).
  // Throws std::invalid_argument if a covariance is not positive definite.
  void finalize();

  // log p(x) of one point x [D], the full mixture density (log-sum-exp over components).
  double log_density(const double* x) const;
  // Mean of log p(x) over X [n, D].
  double mean_log_likelihood(const std::vector<double>& X, int n) const;
  // The max-mixture energy E(x) (see above); if grad is non-null, dE/dx into grad[0..D);
  // if best is non-null, the minimising component.
  double energy(const double* x, double* grad = nullptr, int* best = nullptr) const;
  // The component with the largest weight (the first such one).
  int heaviest() const;

  void save(const std::string& path) const;  // .npz, atomic
  static Gmm load(const std::string& path);  // throws nn::IoError (or std::invalid_argument if not PD)

  const std::vector<double>& precisions() const { return prec_; }  // [K, D, D]
  const std::vector<double>& constants() const { return cst_; }    // [K]: -log w_k + 0.5 log det Sigma_k

 private:
  std::vector<double> prec_, cst_, logdet_;
};

// E(theta) per row on the tape: theta [N, D] -> [N], the max-mixture energy of each row,
// computed in double whatever T is. Backward: d/dtheta = Sigma_k*^-1 (theta - mu_k*) of
// each row's minimising component (the min is piecewise smooth; at a tie the first
// component wins). The Gmm must outlive the forward call only (the gradient is saved).
template <typename T>
nn::Tensor<T> gmm_energy(nn::Tape<T>& tp, const Gmm& gmm, const nn::Tensor<T>& theta);

}  // namespace phd
