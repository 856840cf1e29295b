/*
 * Build configuration of one pitch-law FMU. build.py writes this file for each variant it builds
 * (into the FMU's sources, so that they rebuild the same binary); this copy is the real law.
 *
 *   PITCH_GUID                the FMI 2.0 guid / FMI 3.0 instantiationToken of the variant
 *   PITCH_DEFECT              a planted defect: stale_q, debounce_gt or mode_prev_strut (none: the law)
 *   PITCH_FAULT_AFTER_FRAMES  N: every doStep from frame N on (counted from initialization) fails
 */
#ifndef PITCH_CONFIG_H
#define PITCH_CONFIG_H

#ifndef PITCH_GUID
#define PITCH_GUID "{00000000-0000-0000-0000-000000000000}"
#endif

#endif /* PITCH_CONFIG_H */
