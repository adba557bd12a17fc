/*
 * What the harness needs from a controller adapter (one adapter is linked per program).
 *
 * pil_adapter_prepare maps one recorded input onto the controller's own structs and
 * pil_adapter_collect reads its result: neither is counted.  pil_adapter_run is the
 * controller's step itself, the only call that is counted and stack-probed.
 */
#ifndef PSTA_PIL_ADAPTER_H
#define PSTA_PIL_ADAPTER_H

#include "pil.h"

/* params: the input file's parameter image (n_params bytes, possibly 0).  Returns 0, or
 * non-zero when the image does not fit the controller or the controller refuses it. */
int pil_adapter_init(float dt, const void *params, uint32_t n_params);
void pil_adapter_prepare(const struct pil_input *in);
void pil_adapter_run(void);
void pil_adapter_collect(struct pil_output *out);

#endif
