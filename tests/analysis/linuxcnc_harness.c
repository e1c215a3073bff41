/* Calls the kinematics of a built LinuxCNC kinematics module (.so) outside LinuxCNC.
 *
 *   linuxcnc_harness MODULE.so eval < records   each record: 'f d1 d2 d3' or 'i x y z';
 *                                              prints 'rc o1 o2 o3' (%.17g), the outputs
 *                                              pre-set to 12345 so untouched ones show
 *   linuxcnc_harness MODULE.so time N           ns per kinematicsInverse call (N calls)
 *   linuxcnc_harness MODULE.so type             kinematicsType()
 *
 * The module is opened with RTLD_LAZY: its HAL/RTAPI imports are never called here.
 * Build: cc -O2 -I<linuxcnc include dir> linuxcnc_harness.c -ldl
 */
#include <dlfcn.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "emcpos.h"
#include "kinematics.h"

typedef int (*forward_t)(const double *, EmcPose *, const KINEMATICS_FORWARD_FLAGS *,
                         KINEMATICS_INVERSE_FLAGS *);
typedef int (*inverse_t)(const EmcPose *, double *, const KINEMATICS_INVERSE_FLAGS *,
                         KINEMATICS_FORWARD_FLAGS *);
typedef KINEMATICS_TYPE (*type_t)(void);

int main(int argc, char **argv) {
  void *module;
  forward_t forward;
  inverse_t inverse;
  type_t type;
  KINEMATICS_FORWARD_FLAGS fflags = 0;
  KINEMATICS_INVERSE_FLAGS iflags = 0;
  if (argc < 3) return 2;
  module = dlopen(argv[1], RTLD_LAZY | RTLD_LOCAL);
  if (!module) {
    fprintf(stderr, "dlopen: %s\n", dlerror());
    return 2;
  }
  forward = (forward_t)dlsym(module, "kinematicsForward");
  inverse = (inverse_t)dlsym(module, "kinematicsInverse");
  type = (type_t)dlsym(module, "kinematicsType");
  if (!forward || !inverse || !type) return 2;
  if (strcmp(argv[2], "type") == 0) {
    printf("%d\n", (int)type());
    return 0;
  }
  if (strcmp(argv[2], "eval") == 0) {
    char kind;
    double a, b, c;
    while (scanf(" %c %lf %lf %lf", &kind, &a, &b, &c) == 4) {
      EmcPose pose;
      double joints[9];
      int rc;
      memset(&pose, 0, sizeof(pose));
      if (kind == 'f') {
        joints[0] = a;
        joints[1] = b;
        joints[2] = c;
        pose.tran.x = pose.tran.y = pose.tran.z = 12345.0;
        rc = forward(joints, &pose, &fflags, &iflags);
        printf("%d %.17g %.17g %.17g\n", rc, pose.tran.x, pose.tran.y, pose.tran.z);
      } else {
        pose.tran.x = a;
        pose.tran.y = b;
        pose.tran.z = c;
        joints[0] = joints[1] = joints[2] = 12345.0;
        rc = inverse(&pose, joints, &iflags, &fflags);
        printf("%d %.17g %.17g %.17g\n", rc, joints[0], joints[1], joints[2]);
      }
    }
    return 0;
  }
  if (strcmp(argv[2], "time") == 0 && argc > 3) {
    long n = atol(argv[3]), i;
    struct timespec t0, t1;
    volatile double sink = 0.0;
    EmcPose pose;
    double joints[9];
    memset(&pose, 0, sizeof(pose));
    pose.tran.z = -530.0;
    clock_gettime(CLOCK_MONOTONIC, &t0);
    for (i = 0; i < n; ++i) {
      pose.tran.x = 430.0 + (double)(i & 1023) * 1e-3;
      pose.tran.y = 430.0 - (double)(i & 511) * 1e-3;
      inverse(&pose, joints, &iflags, &fflags);
      sink += joints[0] + joints[1] + joints[2];
    }
    clock_gettime(CLOCK_MONOTONIC, &t1);
    printf("%.3f\n", ((double)(t1.tv_sec - t0.tv_sec) * 1e9 + (double)(t1.tv_nsec - t0.tv_nsec)) /
                         (double)n);
    return sink == 0.5 ? 1 : 0;
  }
  return 2;
}
