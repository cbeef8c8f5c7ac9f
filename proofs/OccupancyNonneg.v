(** * Theorem 4: solutions of the episodic flow equations are nonnegative (the occupancy is a measure).

    [Q i j] (for [i, j < n]) is the probability of moving from transient state [i] to transient state
    [j] under the policy (mass that leaves to terminal states is dropped, so rows sum to at most 1);
    [d0] is the initial distribution restricted to transient states.  The flow equations
    (thesis eq. 4.10, state form) are [x = d0 + Q^T x], i.e. [x j = d0 j + sum_i Q i j * x i].
    "I - Q^T is invertible" is used only through injectivity: [y = Q^T y] forces [y = 0]
    (for a square matrix the two are equivalent).

    Written proof: proofs/occupancy_nonnegative.md.  Numerical test:
    tests/mdp/test_occupancy.py::test_occupancy_satisfies_flow_and_is_nonnegative. *)

From Coq Require Import Reals Lra Lia.
From Safeopt Require Import FiniteSums.
Open Scope R_scope.

(** [(Q^T x) j]. *)
Definition flowT (n : nat) (Q : nat -> nat -> R) (x : nat -> R) : nat -> R :=
  fun j => sum n (fun i => Q i j * x i).

Definition nonneg_matrix (n : nat) (Q : nat -> nat -> R) : Prop :=
  forall i j, (i < n)%nat -> (j < n)%nat -> 0 <= Q i j.

Definition substochastic (n : nat) (Q : nat -> nat -> R) : Prop :=
  forall i, (i < n)%nat -> sum n (fun j => Q i j) <= 1.

(** [I - Q^T] has a trivial kernel. *)
Definition I_minus_QT_injective (n : nat) (Q : nat -> nat -> R) : Prop :=
  forall y, (forall j, (j < n)%nat -> y j = flowT n Q y j) -> forall j, (j < n)%nat -> y j = 0.

Definition nonneg_vector (n : nat) (v : nat -> R) : Prop := forall i, (i < n)%nat -> 0 <= v i.

Definition solves_flow (n : nat) (Q : nat -> nat -> R) (d0 x : nat -> R) : Prop :=
  forall j, (j < n)%nat -> x j = d0 j + flowT n Q x j.

Lemma flowT_nonneg : forall n Q y, nonneg_matrix n Q -> nonneg_vector n y ->
  forall j, (j < n)%nat -> 0 <= flowT n Q y j.
Proof.
  intros n Q y HQ Hy j Hj. apply sum_nonneg. intros i Hi.
  apply Rmult_le_pos; [apply HQ|apply Hy]; assumption.
Qed.

(** Substochastic [Q] does not increase the total mass of a nonnegative vector. *)
Lemma flowT_mass_le : forall n Q y, nonneg_vector n y -> substochastic n Q ->
  sum n (flowT n Q y) <= sum n y.
Proof.
  intros n Q y Hy HS. unfold flowT. rewrite sum_swap. apply sum_le. intros i Hi.
  rewrite sum_scal_r. specialize (HS i Hi). specialize (Hy i Hi).
  replace (y i) with (1 * y i) at 2 by ring. apply Rmult_le_compat_r; assumption.
Qed.

(** A nonnegative [y] with [y <= Q^T y] entrywise is a fixed point of [Q^T]. *)
Lemma subinvariant_is_invariant : forall n Q y, nonneg_matrix n Q -> substochastic n Q ->
  nonneg_vector n y -> (forall j, (j < n)%nat -> y j <= flowT n Q y j) ->
  forall j, (j < n)%nat -> y j = flowT n Q y j.
Proof.
  intros n Q y HQ HS Hy Hle j Hj.
  assert (Hsum : sum n (fun i => flowT n Q y i - y i) = 0).
  { rewrite sum_minus. pose proof (flowT_mass_le n Q y Hy HS).
    assert (sum n y <= sum n (flowT n Q y)) by (apply sum_le; exact Hle). lra. }
  pose proof (sum_nonneg_eq_0 n (fun i => flowT n Q y i - y i)) as H0.
  assert (flowT n Q y j - y j = 0).
  { apply H0; [|exact Hsum|exact Hj]. intros i Hi. specialize (Hle i Hi). lra. }
  lra.
Qed.

(** The theorem: every solution of [x = d0 + Q^T x] is nonnegative. *)
Theorem occupancy_nonnegative : forall n (Q : nat -> nat -> R) (d0 x : nat -> R),
  nonneg_matrix n Q -> substochastic n Q -> I_minus_QT_injective n Q ->
  nonneg_vector n d0 -> solves_flow n Q d0 x ->
  nonneg_vector n x.
Proof.
  intros n Q d0 x HQ HS Hinj Hd0 Hx.
  (* the negative part of x is sub-invariant, hence invariant, hence zero *)
  set (xm := fun j => Rmax 0 (- x j)).
  assert (Hxm : nonneg_vector n xm) by (intros j _; apply Rmax_l).
  assert (Hsub : forall j, (j < n)%nat -> xm j <= flowT n Q xm j).
  { intros j Hj. unfold xm at 1. apply Rmax_lub.
    - apply flowT_nonneg; assumption.
    - rewrite (Hx j Hj). unfold flowT.
      assert (- sum n (fun i => Q i j * x i) <= sum n (fun i => Q i j * xm i)).
      { rewrite <- sum_opp. apply sum_le. intros i Hi.
        assert (0 <= Q i j) by (apply HQ; assumption).
        assert (- x i <= xm i) by (unfold xm; apply Rmax_r). nra. }
      specialize (Hd0 j Hj). lra. }
  assert (Hzero : forall j, (j < n)%nat -> xm j = 0).
  { apply Hinj. apply subinvariant_is_invariant; assumption. }
  intros j Hj. specialize (Hzero j Hj). unfold xm in Hzero.
  assert (- x j <= Rmax 0 (- x j)) by apply Rmax_r. lra.
Qed.

(** Uniqueness: with [I - Q^T] injective there is at most one solution, so the occupancy
    (which is one) is the solution. *)
Theorem flow_solution_unique : forall n (Q : nat -> nat -> R) (d0 x x' : nat -> R),
  I_minus_QT_injective n Q -> solves_flow n Q d0 x -> solves_flow n Q d0 x' ->
  forall j, (j < n)%nat -> x j = x' j.
Proof.
  intros n Q d0 x x' Hinj Hx Hx' j Hj.
  assert (H : forall j, (j < n)%nat -> x j - x' j = 0).
  { apply (Hinj (fun j => x j - x' j)). intros i Hi. rewrite (Hx i Hi), (Hx' i Hi).
    unfold flowT.
    replace (d0 i + sum n (fun i0 => Q i0 i * x i0) - (d0 i + sum n (fun i0 => Q i0 i * x' i0)))
      with (sum n (fun i0 => Q i0 i * x i0) - sum n (fun i0 => Q i0 i * x' i0)) by ring.
    rewrite <- sum_minus. apply sum_ext. intros. ring. }
  specialize (H j Hj). lra.
Qed.

(** The state-action occupancy [mu(s, a) = x(s) pi(a|s)] is then nonnegative too. *)
Corollary occupancy_measure_nonnegative : forall n (Q : nat -> nat -> R) (d0 x : nat -> R)
  (pi : nat -> nat -> R),
  nonneg_matrix n Q -> substochastic n Q -> I_minus_QT_injective n Q ->
  nonneg_vector n d0 -> solves_flow n Q d0 x -> (forall s a, 0 <= pi s a) ->
  forall s a, (s < n)%nat -> 0 <= x s * pi s a.
Proof.
  intros n Q d0 x pi HQ HS Hinj Hd0 Hx Hpi s a Hs.
  apply Rmult_le_pos; [apply (occupancy_nonnegative n Q d0 x); assumption | apply Hpi].
Qed.
