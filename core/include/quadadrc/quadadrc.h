/* quadadrc numeric core: every public header. */
#ifndef QUADADRC_H
#define QUADADRC_H
#include "quadadrc/qa_types.h"
#include "quadadrc/gpio.h"
#include "quadadrc/control.h"
#include "quadadrc/plant.h"
#include "quadadrc/reference.h"
#include "quadadrc/outer_loop.h"
#include "quadadrc/sim.h"
#include "quadadrc/rigid_body.h"
#include "quadadrc/stick_map.h"
#include "quadadrc/betaflight_like.h"
#include "quadadrc/sensing.h"
#include "quadadrc/wind.h"
#include "quadadrc/flight_sim.h"
#endif
