// Public interface of the calibration engine. Eigen only, no I/O.
//
// Model (thesis ch. 1): calibrated C = K (m - b). Hard iron shifts the sphere of raw readings
// by b; soft iron squashes it into an ellipsoid, undone by K. The fit finds K and b so that the
// calibrated samples lie on the unit sphere (or on a sphere of radius `field` when given).
#pragma once

#include <cstddef>
#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "magcal/fit/sample_passes.hpp"
#include "magcal/units.hpp"

namespace magcal::fit {

enum class Model {
  offset,     // sphere: hard iron only, K = I / R
  diagonal,   // axis-aligned ellipsoid: K diagonal
  full,       // general ellipsoid: K any symmetric positive definite (or upper-triangular) matrix
  automatic,  // the richest model the data supports, by the rule documented in fit/README.md
};

enum class Form {
  symmetric,  // K is the principal square root of A (K^T K = A): adds no rotation
  upper,      // K upper-triangular with positive diagonal (Cholesky factor), the thesis's K_m form
};

enum class Verdict { good, marginal, poor };

struct FitOptions {
  Model model = Model::automatic;
  Form form = Form::symmetric;
  // Magnitude of the calibrated field in the user's unit; nullopt means 1 (unit sphere).
  std::optional<double> field;
  // Robust outlier rejection (samples far off the ellipsoid are excluded and counted).
  bool reject_outliers = true;
  // Units of the input, when known, so the field magnitude can be sanity-checked.
  using Units = magcal::Unit;
  Units units = Units::unknown;
};

// Least-squares sphere fit (used for verification of calibrated samples and for raw samples).
struct SphereFit {
  Eigen::Vector3d center = Eigen::Vector3d::Zero();
  double radius = 0;      // mean distance of the samples from the center
  double radius_std = 0;  // standard deviation of the samples' distance from the center
};

// Share of the sphere of directions that holds samples. Directions are taken of the calibrated
// samples (or of m - center), the sphere is split into kCoverageRegions equal-area regions.
struct Coverage {
  double fraction = 0;  // regions_hit / regions_total
  int regions_total = 0;
  int regions_hit = 0;
  std::vector<bool> hit;  // per region, index as region_of_direction()
};

// Why a fit is not `good`, or something worth saying about it. Spelled UPPER_SNAKE only in the
// JSON (to_string); the rules behind each are the table in fit/README.md, "Verdict".
enum class IssueCode {
  low_coverage,        // LOW_COVERAGE
  near_planar,         // NEAR_PLANAR
  high_residual,       // HIGH_RESIDUAL
  weak_determination,  // WEAK_DETERMINATION
  many_outliers,       // MANY_OUTLIERS
  ill_conditioned,     // ILL_CONDITIONED
  field_out_of_range,  // FIELD_OUT_OF_RANGE
  model_reduced,       // MODEL_REDUCED: auto chose a simpler model (informational)
  prior_mismatch,      // PRIOR_MISMATCH: the samples do not fit the prior's K any more
};

struct Issue {
  IssueCode code;
  std::string message;  // one sentence for a person
};

// What a prior that no longer fits (PRIOR_MISMATCH) asks for. Spelled lower_snake only in the
// JSON (to_string); which one, the rule in fit/README.md, "Prior".
enum class PriorRemedy {
  fit_without_prior,  // the samples cover enough of the sphere to fit K on their own
  full_rotation,      // they do not (a short re-check, a cap): calibrate again from a full one
  give_units,         // their field is a unit's factor off the prior's: give their unit
};

// One verdict rule as it applied to a fit: the measured value and the levels beyond which the
// fit is marginal and poor (the rule table, fit/README.md "Verdict"), so a live view can show a
// figure beside its limit. Coverage and planarity are worse when smaller.
struct QualityCheck {
  IssueCode code = IssueCode::low_coverage;
  double value = 0;
  double marginal = 0;         // marginal beyond this
  std::optional<double> poor;  // poor beyond this; nullopt when the rule has no poor level
  bool smaller_is_worse = false;
  bool pass = true;  // not beyond `marginal`
};

struct FitResult {
  Model model = Model::full;  // the model actually fitted (never automatic)
  Form form = Form::symmetric;
  Eigen::Matrix3d K = Eigen::Matrix3d::Identity();
  Eigen::Vector3d b = Eigen::Vector3d::Zero();  // hard-iron offset, input units
  Eigen::Matrix3d K_stddev = Eigen::Matrix3d::Zero();
  Eigen::Vector3d b_stddev = Eigen::Vector3d::Zero();
  double field_radius = 0;         // fitted field magnitude in input units (geometric mean radius)
  double field_radius_stddev = 0;  // jackknife standard deviation of field_radius, input units
  double target_field = 1;         // |K (m - b)| is fitted to this (1 or options.field)
  SphereFit verification;          // sphere fit of the calibrated inliers
  SphereFit uncalibrated;          // sphere fit of the raw inliers
  double noise_sigma = 0;          // estimated sensor noise, input units
  // Largest jackknife standard deviation relative to its scale: K entries against the largest
  // singular value of K, b against field_radius. The verdict's WEAK_DETERMINATION uses it.
  double relative_stddev = 0;
  double condition_number = 1;  // largest / smallest singular value of K (ellipsoid axis ratio)
  int jackknife_groups = 0;     // delete-a-group jackknife replicates behind the stddevs
  Coverage coverage;
  std::size_t samples_total = 0;
  std::size_t samples_used = 0;
  std::size_t outliers = 0;
  std::vector<bool> inlier;  // per input sample
  Verdict verdict = Verdict::poor;
  std::vector<Issue> issues;         // reasons for the verdict (empty when good and nothing to say)
  std::vector<QualityCheck> checks;  // every verdict rule with its value, passed or not
  // What a PRIOR_MISMATCH issue asks for: set with one, only then.
  std::optional<PriorRemedy> prior_remedy;
};

// A fit that cannot be made: too few samples, degenerate geometry, not an ellipsoid, ...
enum class RefusalCode {
  too_few_samples,      // TOO_FEW_SAMPLES
  non_finite_input,     // NON_FINITE_INPUT
  degenerate_geometry,  // DEGENERATE_GEOMETRY
  not_an_ellipsoid,     // NOT_AN_ELLIPSOID
  numerical_failure,    // NUMERICAL_FAILURE
  invalid_option,       // INVALID_OPTION
  outliers_dominate,    // OUTLIERS_DOMINATE: without outlier rejection, a few far samples make
                        // the rest look flat
};

struct FitRefusal {
  RefusalCode code = RefusalCode::numerical_failure;
  std::string message;  // names the problem for a person
};

struct FitOutcome {
  std::optional<FitResult> result;    // set when the fit succeeded (any verdict)
  std::optional<FitRefusal> refusal;  // set otherwise; exactly one of the two is set
  bool ok() const { return result.has_value(); }
};

// Fits a calibration to raw samples (input units). Never throws for bad data: a refusal says why.
// Never returns NaN or Inf in a result. Refusal codes: TOO_FEW_SAMPLES, NON_FINITE_INPUT,
// DEGENERATE_GEOMETRY, NOT_AN_ELLIPSOID, NUMERICAL_FAILURE, OUTLIERS_DOMINATE. Samples needed:
// min_samples(model).
FitOutcome fit_calibration(const std::vector<Eigen::Vector3d>& samples, const FitOptions& options);
// The same over samples read again for each pass (sample_passes.hpp): the same result to the
// bit, except that result.inlier is empty when samples.in_memory() is null (it would be a bit
// per sample). Lets through what samples.pass() throws.
FitOutcome fit_calibration(const SamplePasses& samples, const FitOptions& options);

// An earlier full calibration kept for a quick re-check: its K is held and only b and the
// field scale are fitted (an autopilot's in-flight offset learning does the same), so a small
// rotation suffices. Its uncertainty is carried into the result.
struct Prior {
  Eigen::Matrix3d K = Eigen::Matrix3d::Identity();     // the earlier K (any form)
  Eigen::Matrix3d K_stddev = Eigen::Matrix3d::Zero();  // its stddev, per entry
  double target_field = 1;  // the earlier fit's target: |K (m - b)| = target_field
  double noise_sigma = 0;   // the earlier fit's noise, input units (0: not known)
};

// Fits b and the field scale with K's shape taken from `prior` (fit/README.md, "Prior").
// options.model and options.form are not used: the result's model is `full` when the prior's K
// is not diagonal, and its form the prior's. K = prior.K * (options.field or 1) / (fitted scale *
// prior.target_field). A PRIOR_MISMATCH issue (verdict poor) says the samples do not lie on the
// prior's ellipsoid shape any more (the soft iron changed); result.prior_remedy says whether
// these samples can be fitted again without the prior or a full rotation is needed.
FitOutcome fit_with_prior(const std::vector<Eigen::Vector3d>& samples, const Prior& prior,
                          const FitOptions& options);

// Earth's field at the surface, the range FIELD_OUT_OF_RANGE holds a fitted field to: the World
// Magnetic Model 2020 total intensity spans about 22 uT (South Atlantic Anomaly) to 67 uT (near
// the magnetic poles). magcald's /status sends it, so the page names the range the fit uses.
struct FieldRange {
  double min_ut;
  double max_ut;
};
inline constexpr FieldRange kEarthFieldMicrotesla{22.0, 67.0};

// HIGH_RESIDUAL's levels (fit/README.md, "Verdict"): the calibrated samples' radius_std above
// these fractions of the target field makes a fit marginal, and poor (the public captures are
// 0.013-0.021). `magcal verify` judges a verification by the poor level when given no limits.
inline constexpr double kResidualMarginal = 0.05;
inline constexpr double kResidualPoor = 0.10;

// Fewest samples fit_calibration accepts for a model (automatic: the offset model's minimum).
std::size_t min_samples(Model model);

// Least-squares sphere fit; returns nullopt for fewer than 4 samples or degenerate geometry.
std::optional<SphereFit> fit_sphere(const std::vector<Eigen::Vector3d>& samples);

// Equal-area partition of the unit sphere: kCoverageBands bands of equal height in z (equal
// height bands on a sphere have equal area, Archimedes), each split into kCoverageSectors equal
// sectors of longitude. Region index = band * kCoverageSectors + sector, band 0 at z = -1,
// sector 0 starting at atan2(y, x) = -pi. The browser page uses the same rule.
constexpr int kCoverageBands = 10;
constexpr int kCoverageSectors = 10;
constexpr int kCoverageRegions = kCoverageBands * kCoverageSectors;
// Direction need not be unit length; returns -1 for a zero or non-finite direction.
int region_of_direction(const Eigen::Vector3d& direction);

// Coverage, the one definition: the share of the kCoverageRegions regions hit by the calibrated
// directions K (m - b) of a fit's inliers, under its own K and b (what LOW_COVERAGE and
// coverage_min read). The daemon's session coverage is one fit's as it is (live or final), and
// before the first fit an estimate under a sphere fit's centre with K = I. This is the region
// of one sample m, -1 when K (m - b) is zero or not finite.
int coverage_region(const Eigen::Vector3d& sample, const Eigen::Matrix3d& K,
                    const Eigen::Vector3d& b);

// Coverage of samples seen from `center`, after applying K (pass Identity when not known).
Coverage compute_coverage(const std::vector<Eigen::Vector3d>& samples,
                          const Eigen::Vector3d& center,
                          const Eigen::Matrix3d& K = Eigen::Matrix3d::Identity());

const char* to_string(Model model);
const char* to_string(Form form);
const char* to_string(Verdict verdict);
const char* to_string(IssueCode code);      // "LOW_COVERAGE", ...
const char* to_string(PriorRemedy remedy);  // "fit_without_prior", ...
const char* to_string(RefusalCode code);    // "TOO_FEW_SAMPLES", ...
std::optional<RefusalCode> parse_refusal_code(const std::string& text);
// True when the refusal judges the samples, so another rotation of the unit may fit; false when
// it follows from the options alone (INVALID_OPTION) and refuses every rotation alike.
bool depends_on_samples(RefusalCode code);
// The codes whose depends_on_samples() is `depends`, as printed: "INVALID_OPTION".
std::string refusal_names(bool depends);
std::optional<Model> parse_model(const std::string& text);
std::optional<Form> parse_form(const std::string& text);
// What parse_model and parse_form take, as printed: "auto, offset, diagonal, full".
std::string model_names();
std::string form_names();

}  // namespace magcal::fit
