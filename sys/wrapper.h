/* The PETSc headers mpsph binds. The allowlist in build.rs picks from them. */
#include <petscksp.h>
#include <petscviewer.h>
#include <petscsf.h>
#include "shim.h"
