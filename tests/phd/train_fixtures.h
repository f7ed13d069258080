// tests/phd/train_fixtures.h — what the trainer tests share: the neutral body model and a
// tiny pose dataset (30 training frames of clip 01_01, 10 validation frames of 16_01).
#pragma once

#include "nn/rng.h"
#include "phd/train/motion_data.h"
#include "smpl/body_model.h"

namespace testutil {

inline const smpl::BodyModel& neutral_model() {
  static const smpl::BodyModel m = smpl::BodyModel::load("weights/body/phd_neutral.npz");
  return m;
}

inline phd::PoseDataset tiny_dataset() {
  phd::PoseDataset d;
  d.clip_names = {"01_01", "16_01"};
  d.clip_subject = {1, 16};
  d.clip_split = {0, 1};
  nn::Rng rng(4);
  for (int i = 0; i < 40; ++i) {
    d.clip.push_back(i < 30 ? 0 : 1);
    for (int k = 0; k < 72; ++k) d.poses.push_back(k < 3 ? 0.f : float(0.15 * rng.normal()));
    d.transl.insert(d.transl.end(), {0.f, 0.f, 0.f});
  }
  return d;
}

}  // namespace testutil
