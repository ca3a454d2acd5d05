// Why a session stopped, in an operator's words: the status line, the session history, the live
// card and the map all say a stop reason through this table.

// By the session's "stop_reason", the daemon's spellings (kStopReasonNames in
// daemon/src/session.hpp; daemon_unit_test checks this table has exactly those keys).
// One line each: that test reads the keys from here.
export const STOP_REASONS = {
  requested: 'Stop was pressed or POST /stop sent',
  max_samples: 'it reached its sample limit',
  duration: 'its duration ran out',
  coverage: 'it reached its auto-stop coverage',
  daemon_restart: 'magcald stopped while it collected, keeping what had reached the disk',
  units_changed: 'samples in another unit arrived, none of them added',
  chip_changed: 'another chip was plugged in, none of its samples added',
  gain_changed: 'the gain changed while it collected counts, no sample at the new gain added',
};

// The words for a stop reason; a code this page has no words for (a newer daemon's) shows as
// itself, so the reason is never hidden.
export function stopReasonWords(code) {
  return Object.hasOwn(STOP_REASONS, code) ? STOP_REASONS[code] : String(code);
}
