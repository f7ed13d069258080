#include "eval/validation.h"

#include <vector>

#include "eval/metrics.h"
#include "smpl/body_model.h"

namespace eval {

namespace {

// Mean MPJPE and PA-MPJPE (mm) of pred against truth, both [frames, 24, 3].
void score(const std::vector<float>& pred, const std::vector<float>& truth, int frames, double* mpjpe_mm, double* pa_mm) {
  const size_t J3 = size_t(smpl::kJoints) * 3;
  double e = 0, pa = 0;
  for (int i = 0; i < frames; ++i) {
    e += mpjpe(&pred[size_t(i) * J3], &truth[size_t(i) * J3], smpl::kJoints);
    pa += pa_mpjpe(&pred[size_t(i) * J3], &truth[size_t(i) * J3], smpl::kJoints);
  }
  *mpjpe_mm = frames > 0 ? 1e3 * e / frames : 0;
  *pa_mm = frames > 0 ? 1e3 * pa / frames : 0;
}

}  // namespace

Validation score_validation(const phd::ValidationSamples& s) {
  Validation v;
  score(s.with_beta, s.truth, s.frames, &v.mpjpe_mm, &v.pa_mpjpe_mm);
  score(s.no_beta, s.truth, s.frames, &v.mpjpe_no_beta_mm, &v.pa_no_beta_mm);
  score(s.mean_pose, s.truth, s.frames, &v.mean_pose_mpjpe_mm, &v.mean_pose_pa_mm);
  return v;
}

}  // namespace eval
