(** * Theorem 4c: the occupancy is the Neumann series, the limit of the expected visit counts.

    [occ_T n Q d0 T] is the partial Neumann sum [sum_{t < T} (Q^T)^t d0]: [occ_T 0 = 0] and
    [occ_T (S T) = d0 + Q^T occ_T T], the expected number of visits to each state in steps [0 .. T-1].
    - [visits_duality]: [d0 . visits T = sum_{s in F} occ_T T s]: the backward recursion [visits] of
      VisitsBound.v (the expected count on paths, PathSpace.v's [visits_is_expected_count]) and the forward
      Neumann sums count the same visits;
    - [occupancy_is_neumann_limit]: under Theorem 4's hypotheses the solution [x] of the flow equations
      [x = d0 + Q^T x] is the limit of [occ_T T] as [T -> oo] (the partial sums increase, are bounded by
      [x], and their limit solves the flow equations, whose solution is unique);
    - [occupancy_mass_is_expected_visits]: so [sum_{s in F} x s] is the limit of the expected number of
      visits to [F] within [T] steps from [d0].
    For a discounted problem take [Q = gamma P_pi] and [d0 := (1 - gamma) d0] (PolicyOccupancy.v:
    injective, nonnegative): the occupancy is [(1 - gamma) sum_t gamma^t (P_pi^T)^t d0].

    Written proof: proofs/occupancy_nonnegative.md.  Numerical test:
    tests/proofs/test_path_space.py::test_occupancy_is_the_limit_of_expected_visits. *)

From Coq Require Import Reals Lra Lia.
From Safeopt Require Import FiniteSums OccupancyNonneg VisitsBound FirstStep.
Open Scope R_scope.

Fixpoint occ_T (n : nat) (Q : nat -> nat -> R) (d0 : nat -> R) (T : nat) : nat -> R :=
  match T with
  | O => fun _ => 0
  | S T' => fun j => d0 j + flowT n Q (occ_T n Q d0 T') j
  end.

Lemma flowT_plus : forall n Q (u v : nat -> R) j,
  flowT n Q (fun i => u i + v i) j = flowT n Q u j + flowT n Q v j.
Proof. intros. unfold flowT. rewrite <- sum_plus. apply sum_ext. intros. ring. Qed.

Lemma flowT_ext : forall n Q (u v : nat -> R) j, (forall i, (i < n)%nat -> u i = v i) ->
  flowT n Q u j = flowT n Q v j.
Proof. intros n Q u v j H. unfold flowT. apply sum_ext. intros i Hi. rewrite (H i Hi). reflexivity. Qed.

Lemma flowT_zero : forall n Q j, flowT n Q (fun _ => 0) j = 0.
Proof.
  intros. unfold flowT. transitivity (sum n (fun _ => 0)); [apply sum_ext; intros; ring | apply sum_zero].
Qed.

(** [Q^T] commutes with the partial sums: [Q^T occ_T(d0) = occ_T(Q^T d0)]. *)
Lemma occ_T_shift : forall n Q T (d0 : nat -> R) j,
  flowT n Q (occ_T n Q d0 T) j = occ_T n Q (flowT n Q d0) T j.
Proof.
  intros n Q T. induction T as [|T IH]; intros d0 j; simpl.
  - apply flowT_zero.
  - rewrite flowT_plus. f_equal. apply flowT_ext. intros i _. apply IH.
Qed.

Theorem visits_duality : forall n Q F T (d0 : nat -> R),
  dot n d0 (visits n Q F T) = mass_on n F (occ_T n Q d0 T).
Proof.
  intros n Q F T. induction T as [|T IH]; intros d0.
  - unfold dot, mass_on. simpl. transitivity (sum n (fun _ => 0)).
    + apply sum_ext. intros. ring.
    + apply sum_ext. intros. ring.
  - transitivity (mass_on n F d0 + dot n (flowT n Q d0) (visits n Q F T)).
    + unfold dot, mass_on. simpl. rewrite <- sum_plus. 
      transitivity (sum n (fun s => ind F s * d0 s) + sum n (fun s => d0 s * sum n (fun j => Q s j * visits n Q F T j))).
      * rewrite <- sum_plus. apply sum_ext. intros. ring.
      * rewrite sum_plus. f_equal. unfold flowT.
        transitivity (sum n (fun s => sum n (fun j => d0 s * Q s j * visits n Q F T j))).
        -- apply sum_ext. intros s _. rewrite <- sum_scal_l. apply sum_ext. intros. ring.
        -- rewrite sum_swap. apply sum_ext. intros j _. rewrite <- sum_scal_r. apply sum_ext. intros. ring.
    + rewrite IH. unfold mass_on. simpl. rewrite <- sum_plus. apply sum_ext. intros s _.
      rewrite occ_T_shift. ring.
Qed.

Lemma Un_cv_ext : forall (a b : nat -> R) l, (forall T, a T = b T) -> Un_cv a l -> Un_cv b l.
Proof.
  intros a b l Hab Ha eps Heps. destruct (Ha eps Heps) as [N HN]. exists N. intros T HT.
  rewrite <- Hab. apply HN. exact HT.
Qed.

Theorem occupancy_is_neumann_limit : forall n (Q : nat -> nat -> R) (d0 x : nat -> R),
  nonneg_matrix n Q -> substochastic n Q -> I_minus_QT_injective n Q ->
  nonneg_vector n d0 -> solves_flow n Q d0 x ->
  forall j, (j < n)%nat -> Un_cv (fun T => occ_T n Q d0 T j) (x j).
Proof.
  intros n Q d0 x HQ HS Hinj Hd0 Hx.
  assert (Hxnn : nonneg_vector n x) by (apply (occupancy_nonnegative n Q d0 x); assumption).
  assert (Hle : forall T j, (j < n)%nat -> occ_T n Q d0 T j <= x j).
  { intros T. induction T as [|T IH]; intros j Hj; simpl; [apply Hxnn; exact Hj|].
    rewrite (Hx j Hj). apply Rplus_le_compat_l. unfold flowT. apply sum_le. intros i Hi.
    apply Rmult_le_compat_l; [apply HQ; assumption | apply IH; exact Hi]. }
  assert (Hgrow : forall T j, (j < n)%nat -> occ_T n Q d0 T j <= occ_T n Q d0 (S T) j).
  { intros T. induction T as [|T IH]; intros j Hj.
    - simpl. rewrite flowT_zero. pose proof (Hd0 j Hj). lra.
    - change (occ_T n Q d0 (S T) j) with (d0 j + flowT n Q (occ_T n Q d0 T) j).
      change (occ_T n Q d0 (S (S T)) j) with (d0 j + flowT n Q (occ_T n Q d0 (S T)) j).
      apply Rplus_le_compat_l. unfold flowT. apply sum_le. intros i Hi.
      apply Rmult_le_compat_l; [apply HQ; assumption | apply IH; exact Hi]. }
  (* the partial sums, set to 0 outside 0 .. n-1, so that every coordinate is a bounded increasing sequence *)
  set (u := fun j T => if Nat.ltb j n then occ_T n Q d0 T j else 0).
  assert (Hg : forall j, Un_growing (u j)).
  { intros j T. unfold u. destruct (Nat.ltb_spec j n); [apply Hgrow; assumption | lra]. }
  assert (Hb : forall j, has_ub (u j)).
  { intros j. exists (if Nat.ltb j n then x j else 0). intros y [T ->]. unfold u.
    destruct (Nat.ltb_spec j n); [apply Hle; assumption | lra]. }
  set (L := fun j => proj1_sig (growing_cv (u j) (Hg j) (Hb j))).
  assert (HL : forall j, (j < n)%nat -> Un_cv (fun T => occ_T n Q d0 T j) (L j)).
  { intros j Hj. apply (Un_cv_ext (u j)); [|exact (proj2_sig (growing_cv (u j) (Hg j) (Hb j)))].
    intros T. unfold u. destruct (Nat.ltb_spec j n); [reflexivity | lia]. }
  assert (Hsol : solves_flow n Q d0 L).
  { intros j Hj.
    apply (UL_sequence (fun T => occ_T n Q d0 (S T) j)).
    - pose proof (CV_shift' _ 1 _ (HL j Hj)) as H. apply (Un_cv_ext _ _ _ (fun T => f_equal
        (fun k => occ_T n Q d0 k j) (Nat.add_1_r T)) H).
    - apply (Un_cv_ext (fun T => d0 j + sum n (fun i => Q i j * occ_T n Q d0 T i))); [reflexivity|].
      apply CV_plus; [apply cv_const|].
      apply (sum_cv n (fun T i => Q i j * occ_T n Q d0 T i) (fun i => Q i j * L i)).
      intros i Hi. apply CV_mult; [apply cv_const | apply HL; exact Hi]. }
  intros j Hj. rewrite (flow_solution_unique n Q d0 x L Hinj Hx Hsol j Hj). apply HL. exact Hj.
Qed.

(** The occupancy's mass on [F] is the limit of the expected number of visits to [F] from [d0]. *)
Corollary occupancy_mass_is_expected_visits : forall n (Q : nat -> nat -> R) (F : nat -> bool) (d0 x : nat -> R),
  nonneg_matrix n Q -> substochastic n Q -> I_minus_QT_injective n Q ->
  nonneg_vector n d0 -> solves_flow n Q d0 x ->
  Un_cv (fun T => dot n d0 (visits n Q F T)) (mass_on n F x).
Proof.
  intros n Q F d0 x HQ HS Hinj Hd0 Hx.
  apply (Un_cv_ext (fun T => mass_on n F (occ_T n Q d0 T))); [intros T; symmetry; apply visits_duality|].
  unfold mass_on. apply (sum_cv n (fun T s => ind F s * occ_T n Q d0 T s) (fun s => ind F s * x s)).
  intros s Hs. apply CV_mult; [apply cv_const | apply (occupancy_is_neumann_limit n Q d0 x); assumption].
Qed.

(** ** The value is the occupancy's inner product with the reward (the scaling remarks of Theorems 2, 5)

    If [x] solves the flow equations [x = d0 + Q^T x] and [V] solves the policy-evaluation equations
    [V = r + Q V] (on transient states), then [d0 . V = x . r].  Episodic: [Q = Q_pi], [r = r_pi], so
    [mu . R = d0 . V].  Discounted: [Q = gamma P_pi] and [d0 := (1 - gamma) d0], so
    [mu . R = (1 - gamma) d0 . V] (thesis eq. 3.9's normalisation); the bounds of Theorems 2 and 3 on
    [mu . R] are then bounds on [(1 - gamma) d0 . V], i.e. [2 eps / (1 - gamma)] on [d0 . V]. *)
Theorem value_is_occupancy_dot_reward : forall n (Q : nat -> nat -> R) (d0 x r V : nat -> R),
  solves_flow n Q d0 x ->
  (forall s, (s < n)%nat -> V s = r s + sum n (fun j => Q s j * V j)) ->
  dot n d0 V = dot n x r.
Proof.
  intros n Q d0 x r V Hx HV.
  transitivity (sum n (fun j => (x j - flowT n Q x j) * V j)).
  - unfold dot. apply sum_ext. intros j Hj. rewrite (Hx j Hj). ring.
  - transitivity (sum n (fun i => x i * (V i - sum n (fun j => Q i j * V j)))).
    + unfold flowT.
      transitivity (sum n (fun j => x j * V j) - sum n (fun j => sum n (fun i => Q i j * x i * V j))).
      * rewrite <- sum_minus. apply sum_ext. intros j _. rewrite sum_scal_r. ring.
      * rewrite <- sum_swap. rewrite <- sum_minus. apply sum_ext. intros i _.
        rewrite Rmult_minus_distr_l, <- sum_scal_l. f_equal. apply sum_ext. intros. ring.
    + unfold dot. apply sum_ext. intros i Hi. rewrite (HV i Hi) at 1. ring.
Qed.
