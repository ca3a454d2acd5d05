// What to do about each issue a fit's quality lists, in an operator's words: the guidance and the
// live card say what a verdict asks through this table.

// By the issue's "code", the fit's spellings (to_string(IssueCode), fit/README.md "Verdict";
// daemon_unit_test checks this table has exactly those keys). Each says what the next session
// must do differently, null where the issue asks nothing of it; PRIOR_MISMATCH asks for no new
// session (the samples are fine, the prior's K no longer fits them). One line each: that test
// reads the keys from here.
export const ISSUE_ADVICE = {
  LOW_COVERAGE: 'turn the device through the regions it missed',
  NEAR_PLANAR: 'tilt the device about more than one axis, not round in one plane only',
  HIGH_RESIDUAL: 'keep it away from moving metal, motors and wires carrying current while turning it',
  WEAK_DETERMINATION: 'collect for longer, through more of the sphere',
  MANY_OUTLIERS: 'turn it smoothly with the cable and the mount secure: knocks and a loose connector show as outliers',
  ILL_CONDITIONED: 'move magnetised parts (screws, a speaker) away from the sensor unless they belong to the unit',
  FIELD_OUT_OF_RANGE: 'keep magnets and steel away from the sensor, and check that Fit\'s units are the samples\' own',
  MODEL_REDUCED: null,
  PRIOR_MISMATCH: 'no new session is needed: press Fit, which fits these samples without a prior',
};

// The advice for an issue code, or null (none, or a code this page does not know).
export function issueAdvice(code) {
  return Object.hasOwn(ISSUE_ADVICE, code) ? ISSUE_ADVICE[code] : null;
}
