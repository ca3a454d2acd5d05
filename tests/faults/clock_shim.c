/* LD_PRELOAD for magcald in tests: adds the seconds written in the file named by
 * MAGCAL_TEST_CLOCK_OFFSET_FILE to CLOCK_REALTIME, read at every call, so a test steps the
 * wall clock of a running daemon back or forth without touching the machine's. The steady
 * clock is left alone, as a real clock step leaves it. */
#define _GNU_SOURCE
#include <dlfcn.h>
#include <stdio.h>
#include <stdlib.h>
#include <time.h>

static long offset_s(void) {
  const char* name = getenv("MAGCAL_TEST_CLOCK_OFFSET_FILE");
  FILE* file = name ? fopen(name, "r") : NULL;
  long offset = 0;
  if (file) {
    if (fscanf(file, "%ld", &offset) != 1) offset = 0;
    fclose(file);
  }
  return offset;
}

int clock_gettime(clockid_t clock, struct timespec* now) {
  static int (*real)(clockid_t, struct timespec*);
  if (!real) real = (int (*)(clockid_t, struct timespec*))dlsym(RTLD_NEXT, "clock_gettime");
  const int result = real(clock, now);
  if (result == 0 && (clock == CLOCK_REALTIME || clock == CLOCK_REALTIME_COARSE))
    now->tv_sec += offset_s();
  return result;
}
