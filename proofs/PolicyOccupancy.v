(** * From an LP point to a policy: its occupancy is the LP point (Theorems 2-4, "as used").

    The imitation LPs return an occupancy [mu] in the flow polytope, and safeopt extracts the policy
    [pi(a|s) = mu(s, a) / x(s)] (thesis eq. 3.13; any distribution where [x(s) = sum_a mu(s, a) = 0]).
    The bounds of Theorems 2 and 3 are about [mu]; they are about the extracted policy because, when the
    policy's flow equations have a unique solution, [mu(s, a) = x_pi(s) pi(a|s)] is the policy's own
    occupancy ([extracted_policy_occupancy]).  Uniqueness always holds for discounted problems
    ([discounted_flow_injective]), so there the occupancy is also nonnegative without any invertibility
    hypothesis ([discounted_occupancy_nonnegative]).

    Written proofs: proofs/occupancy_nonnegative.md, proofs/distribution_matching_bound.md.
    Numerical test: tests/mdp/test_occupancy.py::test_occupancy_satisfies_flow_and_is_nonnegative. *)

From Coq Require Import Reals Lra Lia.
From Safeopt Require Import FiniteSums OccupancyNonneg VisitsBound.
Open Scope R_scope.

(** [gamma P] with [0 <= gamma < 1] and [P] substochastic: [I - gamma P^T] is injective. *)
Theorem discounted_flow_injective : forall n (P : nat -> nat -> R) (gamma : R),
  0 <= gamma < 1 -> nonneg_matrix n P -> substochastic n P ->
  I_minus_QT_injective n (fun i j => gamma * P i j).
Proof.
  intros n P gamma Hg HP HS y Hy.
  set (a := fun i => Rabs (y i)).
  assert (Ha : nonneg_vector n a) by (intros i _; apply Rabs_pos).
  (* |y| <= gamma P^T |y| entrywise, so sum |y| <= gamma sum |y| *)
  assert (Hle : forall j, (j < n)%nat -> a j <= gamma * flowT n P a j).
  { intros j Hj. unfold a. rewrite (Hy j Hj). unfold flowT.
    eapply Rle_trans; [apply sum_abs|]. rewrite <- sum_scal_l. right. apply sum_ext. intros i Hi.
    assert (0 <= P i j) by (apply HP; assumption).
    rewrite !Rabs_mult, (Rabs_right gamma), (Rabs_right (P i j)) by lra. ring. }
  assert (Hsum : sum n a <= gamma * sum n a).
  { eapply Rle_trans; [apply sum_le; exact Hle|]. rewrite sum_scal_l.
    apply Rmult_le_compat_l; [lra|]. apply flowT_mass_le; assumption. }
  assert (Hzero : sum n a = 0).
  { assert (0 <= sum n a) by (apply sum_nonneg; exact Ha). nra. }
  intros j Hj. pose proof (sum_nonneg_eq_0 n a Ha Hzero j Hj) as H. unfold a in H.
  destruct (Req_dec (y j) 0) as [E|E]; [exact E|]. exfalso. apply (Rabs_no_R0 _ E). exact H.
Qed.

(** The discounted flow equations [x = (1 - gamma) d0 + gamma P^T x] (thesis eq. 3.10): nonnegative
    solutions, no invertibility hypothesis needed. *)
Corollary discounted_occupancy_nonnegative : forall n (P : nat -> nat -> R) (gamma : R) (d0 x : nat -> R),
  0 <= gamma < 1 -> nonneg_matrix n P -> substochastic n P -> nonneg_vector n d0 ->
  (forall j, (j < n)%nat -> x j = (1 - gamma) * d0 j + flowT n (fun i j => gamma * P i j) x j) ->
  nonneg_vector n x.
Proof.
  intros n P gamma d0 x Hg HP HS Hd0 Hx.
  apply (occupancy_nonnegative n (fun i j => gamma * P i j) (fun j => (1 - gamma) * d0 j) x).
  - intros i j Hi Hj. apply Rmult_le_pos; [lra | apply HP; assumption].
  - intros i Hi. rewrite sum_scal_l. specialize (HS i Hi).
    assert (0 <= sum n (fun j => P i j)) by (apply sum_nonneg; intros; apply HP; lia).
    assert (gamma * sum n (fun j => P i j) <= 1 * sum n (fun j => P i j))
      by (apply Rmult_le_compat_r; lra).
    change (sum n (P i)) with (sum n (fun j => P i j)). lra.
  - apply discounted_flow_injective; assumption.
  - intros j Hj. apply Rmult_le_pos; [lra | apply Hd0; exact Hj].
  - intros j Hj. apply Hx. exact Hj.
Qed.

(** The LP point factors as [mu(s, a) = x(s) pi(a|s)] with [x(s) = sum_a mu(s, a)]. *)
Lemma mu_factors : forall n A (mu pi : nat -> nat -> R),
  (forall s a, (s < n)%nat -> (a < A)%nat -> 0 <= mu s a) ->
  (forall s a, (s < n)%nat -> (a < A)%nat -> 0 < state_mass A mu s -> pi s a = mu s a / state_mass A mu s) ->
  forall s a, (s < n)%nat -> (a < A)%nat -> mu s a = state_mass A mu s * pi s a.
Proof.
  intros n A mu pi Hmu Hpi s a Hs Ha.
  assert (Hx : 0 <= state_mass A mu s) by (apply sum_nonneg; intros b Hb; apply Hmu; assumption).
  destruct (Rle_lt_or_eq_dec 0 (state_mass A mu s) Hx) as [Hpos|Hz].
  - rewrite (Hpi s a Hs Ha Hpos). field. lra.
  - rewrite <- Hz, Rmult_0_l.
    apply (sum_nonneg_eq_0 A (mu s)); [intros b Hb; apply Hmu; assumption | symmetry; exact Hz | exact Ha].
Qed.

(** The extracted policy's occupancy is the LP point: if [x'] solves the policy's flow equations
    [x' = d0 + Q_pi^T x'] and these have at most one solution (a proper policy, or any discounted
    problem), then [mu(s, a) = x'(s) pi(a|s)] for every pair. *)
Theorem extracted_policy_occupancy : forall n A (P : nat -> nat -> nat -> R) (mu pi : nat -> nat -> R)
  (d0 x' : nat -> R),
  (forall s a, (s < n)%nat -> (a < A)%nat -> 0 <= mu s a) ->
  (forall s a, (s < n)%nat -> (a < A)%nat -> 0 < state_mass A mu s -> pi s a = mu s a / state_mass A mu s) ->
  (forall s, (s < n)%nat -> state_mass A mu s = d0 s + sum n (fun s' => sum A (fun a => P s' a s * mu s' a))) ->
  I_minus_QT_injective n (policy_matrix A P pi) ->
  solves_flow n (policy_matrix A P pi) d0 x' ->
  forall s a, (s < n)%nat -> (a < A)%nat -> mu s a = x' s * pi s a.
Proof.
  intros n A P mu pi d0 x' Hmu Hpi Hflow Hinj Hx' s a Hs Ha.
  assert (Hx : solves_flow n (policy_matrix A P pi) d0 (state_mass A mu)).
  { intros j Hj. rewrite (policy_flow_matches_lp n A P mu pi Hmu Hpi j). apply Hflow. exact Hj. }
  rewrite (flow_solution_unique n _ d0 x' (state_mass A mu) Hinj Hx' Hx s Hs).
  apply (mu_factors n A mu pi Hmu Hpi s a Hs Ha).
Qed.

(** ** The discounted case in one theorem: the policy defined everywhere

    The extracted policy [pi] is a sub-distribution on every state (where [x(s) = 0] too: safeopt fills
    those states with the uniform distribution or a given policy), and [P]'s rows are sub-distributions:
    then [Q_pi = policy_matrix A P pi] is nonnegative and substochastic, so the discounted flow
    [x = (1 - gamma) d0 + gamma Q_pi^T x] has at most one solution ([discounted_flow_injective]), the LP
    point's state marginal is one, and the LP point is the policy's own occupancy: no hypothesis on
    the flow equations is left. *)
Lemma policy_matrix_nonneg : forall n A (P : nat -> nat -> nat -> R) (pi : nat -> nat -> R),
  (forall s a s', (s < n)%nat -> (a < A)%nat -> (s' < n)%nat -> 0 <= P s a s') ->
  (forall s a, (s < n)%nat -> (a < A)%nat -> 0 <= pi s a) ->
  nonneg_matrix n (policy_matrix A P pi).
Proof.
  intros n A P pi HP Hpi i j Hi Hj. unfold policy_matrix. apply sum_nonneg. intros a Ha.
  apply Rmult_le_pos; [apply Hpi | apply HP]; assumption.
Qed.

Lemma policy_matrix_substochastic : forall n A (P : nat -> nat -> nat -> R) (pi : nat -> nat -> R),
  (forall s a s', (s < n)%nat -> (a < A)%nat -> (s' < n)%nat -> 0 <= P s a s') ->
  (forall s a, (s < n)%nat -> (a < A)%nat -> sum n (fun s' => P s a s') <= 1) ->
  (forall s a, (s < n)%nat -> (a < A)%nat -> 0 <= pi s a) ->
  (forall s, (s < n)%nat -> sum A (fun a => pi s a) <= 1) ->
  substochastic n (policy_matrix A P pi).
Proof.
  intros n A P pi HP HPs Hpi Hpis i Hi. unfold policy_matrix.
  rewrite sum_swap. eapply Rle_trans; [|apply (Hpis i Hi)]. apply sum_le. intros a Ha.
  rewrite sum_scal_l. specialize (HPs i a Hi Ha). specialize (Hpi i a Hi Ha).
  replace (pi i a) with (pi i a * 1) at 2 by ring. apply Rmult_le_compat_l; assumption.
Qed.

Theorem discounted_extracted_policy_occupancy : forall n A (P : nat -> nat -> nat -> R)
  (mu pi : nat -> nat -> R) (d0 : nat -> R) (gamma : R),
  0 <= gamma < 1 ->
  (forall s a s', (s < n)%nat -> (a < A)%nat -> (s' < n)%nat -> 0 <= P s a s') ->
  (forall s a, (s < n)%nat -> (a < A)%nat -> sum n (fun s' => P s a s') <= 1) ->
  (forall s a, (s < n)%nat -> (a < A)%nat -> 0 <= mu s a) ->
  (forall s a, (s < n)%nat -> (a < A)%nat -> 0 <= pi s a) ->
  (forall s, (s < n)%nat -> sum A (fun a => pi s a) <= 1) ->
  (forall s a, (s < n)%nat -> (a < A)%nat -> 0 < state_mass A mu s -> pi s a = mu s a / state_mass A mu s) ->
  (forall s, (s < n)%nat -> state_mass A mu s =
     (1 - gamma) * d0 s + gamma * sum n (fun s' => sum A (fun a => P s' a s * mu s' a))) ->
  (* the LP point's state marginal solves the policy's discounted flow equations ... *)
  (forall j, (j < n)%nat -> state_mass A mu j =
     (1 - gamma) * d0 j + flowT n (fun i j => gamma * policy_matrix A P pi i j) (state_mass A mu) j) /\
  (* ... and every solution is it, so [mu(s, a) = x(s) pi(a|s)] for the policy's own occupancy [x] *)
  (forall x, (forall j, (j < n)%nat -> x j = (1 - gamma) * d0 j + flowT n (fun i j => gamma * policy_matrix A P pi i j) x j) ->
     forall s a, (s < n)%nat -> (a < A)%nat -> mu s a = x s * pi s a).
Proof.
  intros n A P mu pi d0 gamma Hg HP HPs Hmu Hpi Hpis Hext Hflow.
  set (Pg := fun s a j => gamma * P s a j).
  assert (Hmatrix : forall i j, policy_matrix A Pg pi i j = gamma * policy_matrix A P pi i j).
  { intros i j. unfold policy_matrix, Pg. rewrite <- sum_scal_l. apply sum_ext. intros. ring. }
  assert (HflowT : forall y j, flowT n (policy_matrix A Pg pi) y j
                              = flowT n (fun i j => gamma * policy_matrix A P pi i j) y j).
  { intros y j. unfold flowT. apply sum_ext. intros i _. rewrite Hmatrix. reflexivity. }
  assert (Hinj : I_minus_QT_injective n (policy_matrix A Pg pi)).
  { intros y Hy. apply (discounted_flow_injective n (policy_matrix A P pi) gamma Hg).
    - apply policy_matrix_nonneg; assumption.
    - apply policy_matrix_substochastic; assumption.
    - intros j Hj. rewrite (Hy j Hj). apply HflowT. }
  assert (Hflow' : forall s, (s < n)%nat -> state_mass A mu s =
     (1 - gamma) * d0 s + sum n (fun s' => sum A (fun a => Pg s' a s * mu s' a))).
  { intros s Hs. rewrite (Hflow s Hs). f_equal. rewrite <- sum_scal_l. apply sum_ext. intros s' _.
    rewrite <- sum_scal_l. apply sum_ext. intros a _. unfold Pg. ring. }
  split.
  - intros j Hj. rewrite <- HflowT, (policy_flow_matches_lp n A Pg mu pi Hmu Hext j). apply Hflow'. exact Hj.
  - intros x Hx s a Hs Ha.
    apply (extracted_policy_occupancy n A Pg mu pi (fun s => (1 - gamma) * d0 s) x Hmu Hext Hflow' Hinj).
    + intros j Hj. rewrite (Hx j Hj). f_equal. symmetry. apply HflowT.
    + exact Hs.
    + exact Ha.
Qed.
