(** * Theorem 6 (and 5), the missing link: the true failure probability solves the first-step equations.

    The results of SwitchingPolicy.v hold for any solution [p] of the first-step equations
    [p s = 1] on [F], [p s = sum_j Q s j * p j] off [F].  Here the failure probability itself,
    the supremum over the horizon [T] of the finite-horizon probabilities [hit n Q F T s]
    (VisitsBound.v; PathSpace.v shows they are path probabilities), is proved to be such a solution:
    - [hit_growing]: [hit] is nondecreasing in [T] (for [Q >= 0]);
    - [hit_le_1]: and at most 1 (for [Q] substochastic), so the supremum exists
      ([failure_probability_exists]);
    - [lub_is_limit]: the supremum of a nondecreasing sequence is its limit ([Un_cv], Rseries);
    - [sum_cv]: a finite sum of convergent sequences converges to the sum of the limits;
    - [failure_probability_first_step]: passing to the limit in
      [hit (S T) s = sum_j Q s j * hit T j] gives the first-step equations for the supremum;
    - [switching_improvement_true_probability]: so Theorem 6a applies with [p_IL] the imitation
      policy's true failure probability.

    What stays on paper is only that this supremum is the probability of the event "ever reach F" on
    infinite paths (continuity of the path measure from below).

    Written proof: proofs/switching_policy.md.  Numerical test:
    tests/proofs/test_path_space.py::test_failure_probability_of_a_policy_against_monte_carlo_until_termination. *)

From Coq Require Import Reals Lra Lia.
From Safeopt Require Import FiniteSums OccupancyNonneg VisitsBound SwitchingPolicy.
Open Scope R_scope.

Lemma hit_growing : forall n Q F, nonneg_matrix n Q ->
  forall T s, (s < n)%nat -> hit n Q F T s <= hit n Q F (S T) s.
Proof.
  intros n Q F HQ T. induction T as [|T IH]; intros s Hs.
  - change (hit n Q F 0 s) with 0. apply hit_nonneg; assumption.
  - change (hit n Q F (S T) s) with (if F s then 1 else sum n (fun j => Q s j * hit n Q F T j)).
    change (hit n Q F (S (S T)) s) with (if F s then 1 else sum n (fun j => Q s j * hit n Q F (S T) j)).
    destruct (F s); [lra|]. apply sum_le. intros j Hj.
    apply Rmult_le_compat_l; [apply HQ; assumption | apply IH; exact Hj].
Qed.

Lemma hit_le_1 : forall n Q F, nonneg_matrix n Q -> substochastic n Q ->
  forall T s, (s < n)%nat -> hit n Q F T s <= 1.
Proof.
  intros n Q F HQ HS T. induction T as [|T IH]; intros s Hs; simpl; [lra|].
  destruct (F s); [lra|]. eapply Rle_trans; [|apply (HS s Hs)]. apply sum_le. intros j Hj.
  replace (Q s j) with (Q s j * 1) at 2 by ring.
  apply Rmult_le_compat_l; [apply HQ; assumption | apply IH; exact Hj].
Qed.

(** The supremum over [T] exists from every state. *)
Lemma failure_probability_exists : forall n Q F, nonneg_matrix n Q -> substochastic n Q ->
  forall s, (s < n)%nat -> exists p, is_lub (fun y => exists T, y = hit n Q F T s) p.
Proof.
  intros n Q F HQ HS s Hs.
  destruct (completeness (fun y => exists T, y = hit n Q F T s)) as [p Hp].
  - exists 1. intros y [T ->]. apply hit_le_1; assumption.
  - exists (hit n Q F 0 s). exists 0%nat. reflexivity.
  - exists p. exact Hp.
Qed.

(** The supremum of a nondecreasing sequence is its limit. *)
Lemma lub_is_limit : forall (u : nat -> R) (l : R),
  Un_growing u -> is_lub (fun y => exists T, y = u T) l -> Un_cv u l.
Proof.
  intros u l Hg [Hub Hleast].
  assert (Hb : has_ub u) by (exists l; intros y [T ->]; apply Hub; exists T; reflexivity).
  destruct (growing_cv u Hg Hb) as [l' Hl'].
  assert (E : l' = l).
  { apply Rle_antisym.
    - (* every term is <= l, so the limit is *)
      destruct (Rle_or_lt l' l) as [H|H]; [exact H|]. exfalso.
      destruct (Hl' (l' - l)) as [N HN]; [lra|]. specialize (HN N (Nat.le_refl N)).
      assert (u N <= l) by (apply Hub; exists N; reflexivity).
      unfold R_dist in HN. revert HN. unfold Rabs. destruct (Rcase_abs (u N - l')); intros; lra.
    - apply Hleast. intros y [T ->]. apply growing_ineq; assumption. }
  rewrite <- E. exact Hl'.
Qed.

Lemma cv_const : forall c, Un_cv (fun _ => c) c.
Proof.
  intros c eps Heps. exists 0%nat. intros k _. unfold R_dist.
  replace (c - c) with 0 by ring. rewrite Rabs_R0. exact Heps.
Qed.

(** A finite sum of convergent sequences converges to the sum of the limits. *)
Lemma sum_cv : forall m (f : nat -> nat -> R) (l : nat -> R),
  (forall j, (j < m)%nat -> Un_cv (fun T => f T j) (l j)) ->
  Un_cv (fun T => sum m (f T)) (sum m l).
Proof.
  induction m as [|m IH]; intros f l Hf; simpl.
  - apply cv_const.
  - apply CV_plus.
    + apply IH. intros j Hj. apply Hf. lia.
    + apply Hf. lia.
Qed.

(** The theorem: the supremum over [T] of [hit] solves the first-step equations. *)
Theorem failure_probability_first_step : forall n (Q : nat -> nat -> R) (F : nat -> bool) (p : nat -> R),
  nonneg_matrix n Q ->
  (forall s, (s < n)%nat -> is_lub (fun y => exists T, y = hit n Q F T s) (p s)) ->
  forall s, (s < n)%nat -> (F s = true -> p s = 1) /\ (F s = false -> p s = row n Q p s).
Proof.
  intros n Q F p HQ Hsup.
  assert (Hcv : forall s, (s < n)%nat -> Un_cv (fun T => hit n Q F T s) (p s)).
  { intros s Hs. apply lub_is_limit; [|apply Hsup; exact Hs].
    intros T. apply hit_growing; assumption. }
  assert (Hnext : forall s, (s < n)%nat -> Un_cv (fun T => hit n Q F (S T) s) (p s)).
  { intros s Hs. pose proof (CV_shift' _ 1 _ (Hcv s Hs)) as H. intros eps Heps.
    destruct (H eps Heps) as [N HN]. exists N. intros k Hk. rewrite <- Nat.add_1_r. apply HN. exact Hk. }
  intros s Hs. split; intros EF.
  - apply (UL_sequence (fun T => hit n Q F (S T) s)); [exact (Hnext s Hs)|].
    intros eps Heps. exists 0%nat. intros k _. simpl. rewrite EF. unfold R_dist.
    replace (1 - 1) with 0 by ring. rewrite Rabs_R0. exact Heps.
  - apply (UL_sequence (fun T => hit n Q F (S T) s)); [exact (Hnext s Hs)|].
    assert (Heq : forall T, hit n Q F (S T) s = sum n (fun j => Q s j * hit n Q F T j)).
    { intros T. simpl. rewrite EF. reflexivity. }
    intros eps Heps.
    destruct (sum_cv n (fun T j => Q s j * hit n Q F T j) (fun j => Q s j * p j)) with eps
      as [N HN]; [|exact Heps|].
    + intros j Hj. apply CV_mult; [apply cv_const | apply Hcv; exact Hj].
    + exists N. intros k Hk. rewrite Heq. apply HN. exact Hk.
Qed.

(** Theorem 6a for the true failure probabilities: if [pi_safe] does not increase the imitation
    policy's true failure probability in one step on [U], the switching policy's failure probability
    (any horizon, hence the supremum) is at most the imitation policy's, from every state. *)
Corollary switching_improvement_true_probability : forall n (Q_safe Q_IL : nat -> nat -> R) (U F : nat -> bool)
  (p_IL : nat -> R),
  nonneg_matrix n Q_safe -> nonneg_matrix n Q_IL ->
  (forall s, (s < n)%nat -> is_lub (fun y => exists T, y = hit n Q_IL F T s) (p_IL s)) ->
  (forall s, (s < n)%nat -> U s = true -> F s = false -> row n Q_safe p_IL s <= p_IL s) ->
  forall T s, (s < n)%nat -> hit n (switch U Q_safe Q_IL) F T s <= p_IL s.
Proof.
  intros n Qs Qi U F p HQs HQi Hsup Himp.
  assert (Hfs := failure_probability_first_step n Qi F p HQi Hsup).
  apply switching_improvement; try assumption.
  - intros s Hs. destruct (Hsup s Hs) as [Hub _]. eapply Rle_trans; [|apply Hub; exists 0%nat; reflexivity].
    simpl. lra.
  - intros s Hs EF. apply (proj1 (Hfs s Hs)). exact EF.
  - intros s Hs EF. apply (proj2 (Hfs s Hs)). exact EF.
Qed.
