#include "shim.h"

MPI_Comm mpsph_comm_self(void) { return PETSC_COMM_SELF; }
MPI_Comm mpsph_comm_world(void) { return PETSC_COMM_WORLD; }
int mpsph_abort(int code) { return MPI_Abort(PETSC_COMM_WORLD, code); }
int mpsph_allreduce_sum_f64(double *inout, int n) {
  return MPI_Allreduce(MPI_IN_PLACE, inout, n, MPI_DOUBLE, MPI_SUM, PETSC_COMM_WORLD);
}
int mpsph_allreduce_max_f64(double *inout, int n) {
  return MPI_Allreduce(MPI_IN_PLACE, inout, n, MPI_DOUBLE, MPI_MAX, PETSC_COMM_WORLD);
}
int mpsph_allreduce_sum_i64(long long *inout, int n) {
  return MPI_Allreduce(MPI_IN_PLACE, inout, n, MPI_LONG_LONG, MPI_SUM, PETSC_COMM_WORLD);
}
MPI_Datatype mpsph_mpi_double(void) { return MPI_DOUBLE; }
MPI_Datatype mpsph_mpiu_int(void) { return MPIU_INT; }
MPI_Op mpsph_mpi_replace(void) { return MPI_REPLACE; }
MPI_Op mpsph_mpi_max(void) { return MPI_MAX; }
int mpsph_type_f64_block(int n, MPI_Datatype *t) {
  int rc = MPI_Type_contiguous(n, MPI_DOUBLE, t);
  if (rc) return rc;
  return MPI_Type_commit(t);
}
int mpsph_type_free(MPI_Datatype *t) { return MPI_Type_free(t); }
int mpsph_petsc_free(void *p) { return PetscFree(p); }
