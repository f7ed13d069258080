// phd/data/keypoints_io.h — the files a user brings: 2D keypoints as real detectors write
// them, a camera, a subject.
//
// Keypoint layouts (docs/method.md §13 lists every index map):
//   coco17   COCO-17 order: mmpose 0.x / ViTPose / Sapiens lists [{"keypoints": [x, y, s] x 17,
//            "bbox": [x, y, w, h], "score"}] (or one such object); mmpose >= 1.0 predictions
//            {"instance_info": [{"keypoints": [[x, y]] x 17, "keypoint_scores": [17],
//            "bbox": [[x0, y0, x1, y1]], "bbox_score"}]} and its video form
//            {"instance_info": [{"frame_id", "instances": [...]}]}, and MMPoseInferencer's
//            pred_out_dir files: the instances as a bare list per image, [{"frame_id",
//            "instances"}] per video (boxes as corners wherever the keypoints are pairs); COCO results
//            (Detectron2, AlphaPose --format coco): [{"image_id", "keypoints": [51], "score"}]
//            for many images in one file (AlphaPose's "box": x, y, w, h, as the detector's box).
//   body25   OpenPose BODY_25: {"people": [{"pose_keypoints_2d": [x, y, c] x 25}]}.
//   body25b  OpenPose BODY_25B (Pose2Sim's default): the same file, 75 numbers, but
//            indices 0-16 in COCO order, 17 neck, 18 head top, 19-24 the feet.
//   coco18   OpenPose COCO-18 (--model_pose COCO): 54 numbers; also AlphaPose --format open
//            (its sep-json/ files, or its one file of such frames keyed by image name).
//   halpe26  AlphaPose Halpe-26: COCO-17, head, neck, hip, then the feet (78 numbers).
//   wholebody133  COCO-WholeBody (mmpose wholebody models, RTMPose / RTMW, DWPose, rtmlib): 0-16
//            COCO-17, 17-22 the feet (left big toe, small toe, heel, then right), 23-90 the
//            face, 91-132 the hands (399 numbers; face and hands are not read).
//   openpose134  COCO-WholeBody in OpenPose's order (DWPose, rtmlib's to_openpose=True): a neck
//            inserted, 0-17 as COCO-18, 18-23 the feet as wholebody133's, 24-91 the face,
//            92-133 the hands (402 numbers).
//   halpe136 AlphaPose Halpe full body (halpe_136): 0-25 as Halpe-26, 26-93 the face, 94-135
//            the hands (408 numbers; face and hands are not read).
//   blazepose33  MediaPipe Pose (BlazePose) landmarks, also ML Kit's pose detection's: 0 nose, 2 / 5 the eyes, 7 / 8 the ears,
//            11-16 shoulders, elbows, wrists, 23-28 hips, knees, ankles, 29 / 30 the heels,
//            31 / 32 the foot tips (read as the big toes), left before right (99 numbers; as
//            MediaPipe writes them, x, y often normalised to the image, then scaled; a NumPy
//            [frames, 33, 4] array is x, y, z, visibility, z not read). Also as MediaPipe's
//            JSON: {"landmark": [{"x", "y", "z", "visibility"}]} (protobuf's MessageToJson)
//            or {"landmarks" / "pose_landmarks": [...] or one list per person}, one file per
//            frame; the confidence is "visibility" (else "presence", else 1).
//   Each of these in any of the containers above (mmpose 0.x / 1.x, COCO results, AlphaPose).
// Under `auto` the layout follows from the content (the count of numbers, the keys) and,
// for the two 75-number layouts, from the geometry: BODY_25's index 1 is the neck between
// the shoulders (2, 5), BODY_25B's an eye by the nose (and, for an upper body, BODY_25B's
// 17 the neck between the shoulders 5, 6, BODY_25's an ear); a folder is decided as a
// whole, and files that disagree are an error naming one. Confidences are shares of 1; a
// video whose largest is above 50 (and at most 100) is in percent and divided by 100 (the
// body's points decide: a whole-body layout's face and hand scores are not counted, and a
// negative one of theirs, unlike a body point's, is no error).
//
// Every person of a frame is kept (`people`); which one is the subject is decided across
// frames (phd/data/track.h). A frame with nobody (OpenPose's "people": [], Pose2Sim's
// [{}], an empty list, all confidences zero) is a frame without candidates, not an error;
// so is each frame id a COCO results or mmpose video file leaves out when its ids are a
// video's frame numbers (filled, named like the others, and said in the format note).
// Coordinates are image pixels; a point with NaN or null for x, y or its score is absent
// (confidence 0), as exporters write a point not found. Every malformed file is an IoError naming the file and
// what is wrong.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "nn/io/json.h"
#include "smpl/body_model.h"
#include "smpl/camera.h"

namespace phd {

constexpr int kFeet = 6;            // big toe, small toe, heel; left then right (smpl::kExtraNames[5..10])
constexpr int kFirstFootExtra = 5;  // the feet's first index among the body model's 21 vertex keypoints

enum class KeypointFormat { Auto, Coco17, Body25, Body25B, Coco18, Halpe26, WholeBody133, Halpe136, OpenPose134, BlazePose33 };
const char* format_name(KeypointFormat f);          // "coco17", "body25", ...
KeypointFormat parse_format(const std::string& s);  // throws std::invalid_argument naming the choices

// One detected person, in the common layout the fitting reads.
struct Person {
  float coco[smpl::kCocoKeypoints * 3];  // x, y, confidence in COCO-17 order (confidence 0: absent)
  float feet[kFeet * 3];                 // the foot points, or confidence 0 when the layout has none
  float head_top[3];                     // the top of the head (BODY_25B, Halpe), or confidence 0 when the layout has none
  float bbox[4] = {0, 0, 0, 0};          // x, y, w, h: the detector's box, else from the keypoints
  bool detector_bbox = false;            // bbox came from the file
  float score = 0;                       // the detector's score, else the mean keypoint confidence
  bool detector_score = false;           // score came from the file
  int index = 0;                         // its place in the file
};

// One frame: a file, or one image of a many-image file.
struct Keypoints2D {
  std::string source;  // the file (and "#image" for many-image files)
  std::string image;   // the image's name without extension, to find it in --frames
  // Why the file could not be read ("" when it was): a file of a folder that is not JSON at
  // all (cut short, empty), read as a frame with nobody (read_keypoint_sequence).
  std::string unreadable;
  KeypointFormat format = KeypointFormat::Coco17;
  std::vector<Person> people;  // every usable person, in file order
  // The subject: after read, the highest-scoring person; after tracking, the tracked one
  // (phd/data/track.h). subject < 0: none (coco, feet and head_top all zero).
  int subject = -1;
  float coco[smpl::kCocoKeypoints * 3];
  float feet[kFeet * 3];
  float head_top[3];
  float bbox[4] = {0, 0, 0, 0};
  bool has_bbox = false;
  float score = 0;

  void select(int person);  // sets subject and copies that person's points (-1: none)
  void select_highest();    // select() of the highest-scoring person, the first of equals (none when nobody)
};

// What was read from a file or folder, frames in order (files by name; the images of a
// many-image file by image name), and how the layout was decided.
struct KeypointSequence {
  std::vector<Keypoints2D> frames;
  KeypointFormat format = KeypointFormat::Coco17;
  std::string format_note;  // e.g. "body25b (told from the geometry: 97 of 100 files)"
};

// True when 5 or more of the COCO points (coco [51]) are seen and they all lie on one line or
// at one spot: their spread across the line of best fit under 2 % of their spread along it (a
// real body's is 10 % or more even side-on with the arms down). No detector sees a body so:
// an exporter wrote one coordinate for both, or a constant.
bool keypoints_on_a_line(const float* coco);

// Names in natural order: digit runs compare as numbers ("frame2" < "frame10"), the rest as text.
bool natural_less(const std::string& a, const std::string& b);

// Per frame: true where frames of the video are missing just before it. The frames' numbers
// are the last digit run of their image names (cam01.0042 is 42); the video's step is the
// most common difference between neighbours (1, or 5 for every fifth frame kept), and a
// frame whose number lies more than one step past its predecessor's follows a gap. All
// false when the names do not number the frames (a name without digits, numbers not rising).
std::vector<uint8_t> frame_number_gaps(const std::vector<Keypoints2D>& frames);

// A folder (every *.json in it, any case of the extension, hidden files and folders left out,
// in the natural order of the names: frame_2 before frame_10)
// or one file.
KeypointSequence read_keypoint_sequence(const std::string& path, KeypointFormat format = KeypointFormat::Auto);
// Its frames.
std::vector<Keypoints2D> read_keypoints(const std::string& path, KeypointFormat format = KeypointFormat::Auto);
// The frames in one file's text (source names it in messages); 75-number OpenPose files are
// decided from this file alone under Auto.
std::vector<Keypoints2D> parse_keypoint_frames(const std::string& text, const std::string& source,
                                               KeypointFormat format = KeypointFormat::Auto);
// One frame: the file must hold one image.
Keypoints2D parse_keypoints(const std::string& text, const std::string& source, KeypointFormat format = KeypointFormat::Auto);
Keypoints2D read_keypoints_file(const std::string& path, KeypointFormat format = KeypointFormat::Auto);
// True when every point with a positive confidence, of every person in every frame (at
// least one point in all), lies in [-1, 2] x [-1, 2]: coordinates normalised to the image
// size (as MediaPipe and some exporters write them, a point past the edge beyond [0, 1])
// rather than pixels, which would put a whole person inside three pixels.
bool normalised_coordinates(const std::vector<Keypoints2D>& frames);
// Every x times sx and y times sy: the people's points and boxes and the selected subject's.
void scale_coordinates(std::vector<Keypoints2D>& frames, double sx, double sy);

// True when the frame has no subject or every subject confidence is zero.
bool all_zero_confidence(const Keypoints2D& k);

void write_coco_keypoints(const std::string& path, const float kp17[smpl::kCocoKeypoints * 3], const float bbox[4], float score);
void write_openpose_keypoints(const std::string& path, const float kp25[75]);
// BODY_25 index of each COCO-17 keypoint.
extern const int kBody25OfCoco[smpl::kCocoKeypoints];

// A camera file, told from its content:
//   JSON {"width": W, "height": H, "fx": F, "fy": F, "cx": C, "cy": C} ("focal" may replace
//   fx and fy; cx, cy default to the image centre), or the intrinsics as a 3 x 3 matrix
//   ("K", "camera_matrix", "intrinsics", "intrinsic_matrix" or "matrix": nested rows, nine
//   numbers, or OpenCV's {"rows": 3, "cols": 3, "data": [...]}) with the size as "size" /
//   "image_size" / "resolution" [w, h] or "image_width" / "image_height";
//   several such cameras as the members of one JSON object, or a calibration TOML (Pose2Sim,
//   Anipose: a [table] per camera with size = [w, h] and matrix = [[fx, 0, cx], [0, fy,
//   cy], [0, 0, 1]]). Lens distortion and the extrinsics are not read.
// Of several cameras, the one named choice.name (a table's key or its "name"; letters and
// digits compared, case aside), else the one whose name appears in choice.hint (e.g. the
// keypoint folder's path: "cam_01" in ".../cam01/..."), when exactly one does; *chosen gets
// its name ("" for a file of one camera). Throws nn::IoError naming the file and the problem.
// *notes (when given) gets what was read but is not used or was assumed: non-zero lens
// distortion coefficients (not modelled), a fisheye calibration ("fisheye = true": not
// modelled either), a principal point missing (the image centre), and camera_doubts' lines.
struct CameraChoice {
  std::string name, hint;
};
smpl::Camera read_camera(const std::string& path, const CameraChoice& choice = {}, std::string* chosen = nullptr,
                         std::vector<std::string>* notes = nullptr);
// What a camera may have but seldom does, one line each ("" nothing): a principal point
// more than half the image outside it (a crop of a larger image's camera, or the intrinsics
// of another image size), pixels far from square (fy / fx outside [0.9, 1.1]: real
// calibrations agree within a few per cent).
std::vector<std::string> camera_doubts(const smpl::Camera& K);
// Throws nn::IoError ("where: ...") unless the image size is positive, the focal lengths
// lie in [0.1 x the image's larger side, 1e6] pixels (shorter: normalised intrinsics, or a
// lens past 157 degrees) within a factor 2 of each other, and the principal point within ten
// image sizes of the image.
// read_camera checks with it, and phd_fit with it for --focal and the assumed camera.
void check_camera(const smpl::Camera& K, const std::string& where);
void write_camera(const std::string& path, const smpl::Camera& K);
// The camera file's object (results files embed it).
json::Value camera_json(const smpl::Camera& K);

// {"height": metres, "weight": kilograms}; either may be absent (NaN here).
struct Subject {
  double height, weight;
};
Subject read_subject(const std::string& path);
void write_subject(const std::string& path, const Subject& s);

}  // namespace phd
