// What to do about each issue a fit's quality lists, and about each failing check of the
// station's acceptance limits, in an operator's words: the guidance and the live card say what a
// verdict and an acceptance FAIL ask through these tables.

// By the issue's "code", the fit's spellings (to_string(IssueCode), fit/README.md "Verdict";
// daemon_unit_test checks this table has exactly those keys). Each says what the next session
// must do differently, null where the issue asks nothing of it; PRIOR_MISMATCH's is the fit's
// own choice (PRIOR_REMEDY_ADVICE below), so here it is null. One line each: that test reads
// the keys from here.
export const ISSUE_ADVICE = {
  LOW_COVERAGE: 'turn the device through the regions it missed',
  NEAR_PLANAR: 'tilt the device about more than one axis, not round in one plane only',
  HIGH_RESIDUAL: 'keep it away from moving metal, motors and wires carrying current while turning it',
  WEAK_DETERMINATION: 'collect for longer, through more of the sphere',
  MANY_OUTLIERS: 'turn it smoothly with the cable and the mount secure: knocks and a loose connector show as outliers',
  ILL_CONDITIONED: 'move magnetised parts (screws, a speaker) away from the sensor unless they belong to the unit',
  FIELD_OUT_OF_RANGE: 'keep magnets and steel away from the sensor, and check that Fit\'s units are the samples\' own',
  MODEL_REDUCED: null,
  PRIOR_MISMATCH: null,
};

// The advice for an issue code, or null (none, or a code this page does not know).
export function issueAdvice(code) {
  return Object.hasOwn(ISSUE_ADVICE, code) ? ISSUE_ADVICE[code] : null;
}

// What a prior that no longer fits asks for, by the result's quality.prior_remedy: the fit
// chooses it from whether these samples cover enough of the sphere to fit K on their own
// (to_string(PriorRemedy), fit/README.md "Prior"; daemon_unit_test checks this table has exactly
// those keys). One line each: that test reads the keys from here.
export const PRIOR_REMEDY_ADVICE = {
  fit_without_prior: 'no new session is needed: press Fit, which fits these samples without a prior (they cover enough of the sphere to fit K on their own)',
  full_rotation: 'start a new session and turn the device through the whole sphere, then Fit without a prior: these samples cover too little of it to fit K on their own',
  give_units: 'check that Fit\'s units are the samples\' own: their field is more than 2 times off the prior\'s, as samples in another unit would be',
};

// The advice for a prior remedy, or null (a result without one, or one this page does not know).
export function priorRemedyAdvice(remedy) {
  return Object.hasOwn(PRIOR_REMEDY_ADVICE, remedy) ? PRIOR_REMEDY_ADVICE[remedy] : null;
}

// By the acceptance check's "name" (report/src/acceptance.cpp's table, README.md "Rig
// integration", and field_mismatch, which fails a verification whatever the limits;
// daemon_unit_test checks this table has exactly those keys). Each says what the next session
// (or Fit) must do differently for the check to pass, null where the verdict's own issues say it.
// One line each: that test reads the keys from here.
export const ACCEPTANCE_ADVICE = {
  radius_std_max: 'keep it away from moving metal, motors and wires carrying current, and turn it smoothly: the calibrated radius scatters more than the station allows',
  center_max: 'turn it through the whole sphere, not one side of it, so the offset b is pinned down',
  residual_rms_max: 'calibrate this unit again: the calibration no longer fits its samples (its hard or soft iron changed)',
  radius_min: 'check that Fit\'s target field and units are the ones the station expects',
  radius_max: 'check that Fit\'s target field and units are the ones the station expects',
  coverage_min: 'turn the device through the regions it missed, until the coverage reaches the station\'s limit',
  b_stddev_max: 'collect for longer, through more of the sphere, so the offset b is known more closely',
  field_ut_min: 'check Fit\'s units and keep magnets and steel away: the field the samples show is below the station\'s range',
  field_ut_max: 'check Fit\'s units and keep magnets and steel away: the field the samples show is above the station\'s range',
  verdicts: null,
  field_mismatch: 'verify with samples in the calibration\'s unit: these look like another unit\'s',
};

// The advice for a failing acceptance check, or null (none, or a check this page does not know).
export function acceptanceAdvice(name) {
  return Object.hasOwn(ACCEPTANCE_ADVICE, name) ? ACCEPTANCE_ADVICE[name] : null;
}

// What a refused fit (POST /fit's 422, /status fit_refusal) asks, by the refusal's code
// (fit/src/codes.cpp, report/src/result_json.cpp's prior refusals); a code not here asks for a
// new session turned through the whole sphere, the refusal's message saying why. A refused
// prior asks nothing of the samples, which are kept.
export const REFUSAL_ADVICE = {
  TOO_FEW_SAMPLES: 'start a new session that collects more samples (a larger max samples or a longer duration), then Fit again',
  INVALID_OPTION: 'change Fit\'s options as the refusal says, then Fit again: the samples are kept',
  BAD_PRIOR: 'Fit again without that prior, or with another session\'s: the samples are kept',
  PRIOR_UNITS: 'Fit again without a prior, or with one fitted in these samples\' unit: the samples are kept',
  PRIOR_GAIN: 'Fit again without a prior, or set the bridge back to the prior\'s range and collect a new session: counts at two gains do not share a calibration',
};

export function refusalAdvice(code) {
  return Object.hasOwn(REFUSAL_ADVICE, code) ? REFUSAL_ADVICE[code]
    : 'start a new session and turn the device smoothly through the whole sphere, then Fit again';
}
