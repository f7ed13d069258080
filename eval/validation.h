// eval/validation.h — the training run's validation figures (phd_train prints them): one
// prior sample's joint errors on fixed validation frames, with the true beta and with beta
// zeroed, and the normaliser's mean pose as a reference.
#pragma once

#include "phd/train/trainer.h"

namespace eval {

struct Validation {
  double mpjpe_mm = 0, pa_mpjpe_mm = 0;            // one prior sample, the true beta
  double mpjpe_no_beta_mm = 0, pa_no_beta_mm = 0;  // one prior sample, beta zeroed
  double mean_pose_mpjpe_mm = 0, mean_pose_pa_mm = 0;
};

// MPJPE and PA-MPJPE (eval/metrics.h) of each set of samples against the truth, in mm.
Validation score_validation(const phd::ValidationSamples& s);

}  // namespace eval
